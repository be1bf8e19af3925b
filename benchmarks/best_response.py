"""The EA-UAV's best response (17): what each candidate grid costs and how close it gets to the optimum.

    python benchmarks/best_response.py            # full run (~5 min on 2 cores)
    python benchmarks/best_response.py --quick    # smoke run

The best response is exact over a candidate set (docs/MODEL.md [I-12]): ``ea_rings`` x
``ea_angles`` reachable points plus "stay", optionally refined by a second ring around the first
argmax (``ea_refine``). For several grids this measures, in one run on the same machine:

  * quality: on states of random-action rollouts, the expected E(t) the grid's choice achieves
    divided by the best of a dense grid (12 rings x 48 angles + refine, 625 candidates), over
    states where the dense optimum eavesdrops anything: mean, 5th percentile, share >= 0.99;
  * cost: env steps/s of the default rollout (random valid actions, 1,024 envs, batch sharded
    over all devices) with that grid, with the static follower (no best response at all) as the
    floor, and with the best response's fixed part alone (the predicted slot; and one candidate),
    all compiled first and then timed interleaved, best of ``--repeats``.

Writes ``benchmarks/results/best_response.json`` and ``.png``.
"""

from __future__ import annotations

import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")

import argparse  # noqa: E402
import json  # noqa: E402
import pathlib  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import Mesh, NamedSharding, PartitionSpec  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from env_throughput import make_rollout  # noqa: E402

import jaxdt  # noqa: E402
from jaxdt.envs import actions, eavesdropper  # noqa: E402
from jaxdt.envs.secure_uav import SecureUAV, bs_position, fly  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"

# (rings, angles, refine); the default (1, 8, True) is marked in the output
GRIDS = [
    (1, 3, False),
    (1, 4, False),
    (1, 4, True),
    (1, 8, False),
    (1, 6, True),
    (1, 8, True),
    (1, 16, False),
    (1, 16, True),
    (2, 8, True),
]
ORACLE = (12, 48, True)


class PredictedSlotOnly(SecureUAV):
    """A measuring device, not a follower: the best response's fixed part (the slot the EA-UAV
    predicts, ``expected_plan``) is computed, then the EA-UAV stays. Its cost minus the static
    follower's is what any candidate grid pays before its first candidate."""

    def follow(self, state, uav_pos, dec, params, bs, exo=None):
        plan = eavesdropper.expected_plan(
            state.world, state.ea_pos, uav_pos, state.queue, state.buffer, dec, params, bs
        )
        zero = jnp.zeros(())
        # a vanishing dependence on the result keeps XLA from dropping the work; nothing moves
        return state.ea_pos + 1e-30 * self.work(state, uav_pos, dec, params, plan), zero, zero

    def work(self, state, uav_pos, dec, params, plan):
        return plan.sent.sum() + plan.collected.sum() + plan.rate_gu.sum() + plan.rate_uu.sum()


class OneCandidate(PredictedSlotOnly):
    """As ``PredictedSlotOnly`` and the score of one candidate (staying): a grid of size 1."""

    def work(self, state, uav_pos, dec, params, plan):
        score = eavesdropper.safe_scores(
            state.ea_pos[None], state.world, uav_pos, plan, dec, params
        )[0]
        return jnp.maximum(score, 0.0)


def num_candidates(rings: int, angles: int, refine: bool) -> int:
    return 1 + rings * angles + (angles if refine else 0)


def sample_states(env, params, num_envs: int, num_steps: int, every: int, key):
    """States reached by random valid actions, and the next action. -> (states, actions), leading axis S."""
    space = env.action_space(params)

    def collect(key):
        k_reset, key = jax.random.split(key)
        _, state = jax.vmap(env.reset, (0, None))(jax.random.split(k_reset, num_envs), params)

        def body(carry, _):
            state, key = carry
            key, k_act, k_step, k_next = jax.random.split(key, 4)
            act = jax.vmap(space.sample)(jax.random.split(k_act, num_envs))
            _, state, *_ = jax.vmap(env.step, (0, 0, 0, None))(
                jax.random.split(k_step, num_envs), state, act, params
            )
            return (state, key), (state, jax.vmap(space.sample)(jax.random.split(k_next, num_envs)))

        _, out = jax.lax.scan(body, (state, key), None, length=num_steps)
        return out

    states, acts = jax.jit(collect)(key)

    def pick(tree):  # every ``every``-th slot, [T, N, ...] -> [T / every * N, ...]
        return jax.tree.map(lambda a: a[every - 1 :: every].reshape(-1, *a.shape[2:]), tree)

    return pick(states), pick(acts)


def achieved(cfg, states, acts, params):
    """Expected E(t) (safety-penalised score) at the position each state's best response picks. -> [S]."""
    bs = bs_position(params)

    def one(state, act):
        dec = actions.decode(act, params)
        uav_pos = fly(state.uav_pos, dec, params)
        pos = eavesdropper.best_response(
            cfg, state.world, state.ea_pos, uav_pos, state.queue, state.buffer, dec, params, bs
        )
        plan = eavesdropper.expected_plan(
            state.world, state.ea_pos, uav_pos, state.queue, state.buffer, dec, params, bs
        )
        return eavesdropper.safe_scores(pos[None], state.world, uav_pos, plan, dec, params)[0]

    # lax.map over chunks keeps the dense oracle's [chunk, 625, Q] intermediates small
    chunk = 128
    if states.time.shape[0] % chunk:
        raise ValueError(f"{states.time.shape[0]} states is not a multiple of the chunk {chunk}")
    tree = jax.tree.map(lambda a: a.reshape(-1, chunk, *a.shape[1:]), (states, acts))
    return np.asarray(jax.jit(lambda t: jax.lax.map(lambda c: jax.vmap(one)(*c), t))(tree)).reshape(
        -1
    )


def timed(envs: dict, params: dict, num_envs: int, num_steps: int, repeats: int) -> dict:
    """steps/s of each env's rollout: all compiled first, then timed interleaved, best of ``repeats``."""
    mesh = Mesh(np.array(jax.devices()), ("batch",))
    keys = jax.device_put(
        jax.random.split(jax.random.PRNGKey(0), num_envs),
        NamedSharding(mesh, PartitionSpec("batch")),
    )
    fns = {}
    for name, env in envs.items():
        fns[name] = make_rollout(env, params[name], num_envs, num_steps)
        fns[name](keys).block_until_ready()  # compile
    best = dict.fromkeys(envs, np.inf)
    for _ in range(repeats):
        for name, fn in fns.items():
            t = time.perf_counter()
            fn(keys).block_until_ready()
            best[name] = min(best[name], time.perf_counter() - t)
    return {name: num_envs * num_steps / best[name] for name in envs}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes (smoke run)")
    ap.add_argument("--repeats", type=int, default=None, help="timing repeats (best of)")
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    grids = GRIDS[:3] + [(1, 8, True)] if args.quick else GRIDS
    repeats = args.repeats or (1 if args.quick else 5)
    num_envs, num_steps = (64, 10) if args.quick else (1024, 100)

    env, params = jaxdt.make("SecureUAV-v0")
    default = (env.cfg.ea_rings, env.cfg.ea_angles, env.cfg.ea_refine)
    states, acts = sample_states(
        env, params, 64 if args.quick else 512, 20 if args.quick else 60, 10, jax.random.PRNGKey(1)
    )
    oracle = achieved(
        env.cfg.replace(ea_rings=ORACLE[0], ea_angles=ORACLE[1], ea_refine=ORACLE[2]),
        states,
        acts,
        params,
    )
    active = oracle > 1e-6
    print(f"{active.size} states, the dense optimum eavesdrops in {active.mean():.0%} of them")

    def name(g):
        return f"{g[0]}x{g[1]}{'+refine' if g[2] else ''}"

    envs, env_params = {}, {}
    for g in grids:
        envs[name(g)], env_params[name(g)] = jaxdt.make(
            "SecureUAV-v0", ea_rings=g[0], ea_angles=g[1], ea_refine=g[2]
        )
    envs["static"], env_params["static"] = jaxdt.make("SecureUAV-v0", follower="static")
    for cls in (PredictedSlotOnly, OneCandidate):
        envs[cls.__name__], env_params[cls.__name__] = cls(env.cfg), params
    speed = timed(envs, env_params, num_envs, num_steps, repeats)

    rows = []
    for g in grids:
        ratio = achieved(
            env.cfg.replace(ea_rings=g[0], ea_angles=g[1], ea_refine=g[2]), states, acts, params
        )[active]
        ratio = ratio / oracle[active]
        row = {
            "rings": g[0],
            "angles": g[1],
            "refine": g[2],
            "candidates": num_candidates(*g),
            "default": g == default,
            "steps_per_s": speed[name(g)],
            "ratio_mean": float(ratio.mean()),
            "ratio_p5": float(np.percentile(ratio, 5)),
            "share_ge_0.99": float((ratio >= 0.99).mean()),
        }
        rows.append(row)
        print(
            f"{name(g):12s} {row['candidates']:3d} candidates: {row['steps_per_s']:9,.0f} steps/s   E / E_dense: mean "
            f"{row['ratio_mean']:.4f}, p5 {row['ratio_p5']:.4f}, >= 0.99 in {row['share_ge_0.99']:.1%}"
            + ("   <- default" if row["default"] else "")
        )
    print(f"static follower (no best response): {speed['static']:9,.0f} steps/s")
    print(
        f"fixed part: predicted slot only {speed['PredictedSlotOnly']:9,.0f} steps/s, "
        f"+ one candidate {speed['OneCandidate']:9,.0f} steps/s"
    )
    us = {k: 1e6 / v for k, v in speed.items()}
    fixed = {
        "predicted_slot_us": us["PredictedSlotOnly"] - us["static"],
        "one_candidate_us": us["OneCandidate"] - us["static"],
        "budget_at_200k_us": 1e6 / 200_000 - us["static"],
    }
    print(
        f"per env step: the predicted slot costs {fixed['predicted_slot_us']:.2f} us, with one candidate "
        f"{fixed['one_candidate_us']:.2f} us; a 200k steps/s target leaves {fixed['budget_at_200k_us']:.2f} us "
        "beyond the static follower's step"
    )
    res = {
        "machine": {
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "devices": len(jax.devices()),
        },
        "versions": {"jax": jax.__version__, "jaxdt": jaxdt.__version__},
        "command": "python benchmarks/best_response.py" + (" --quick" if args.quick else ""),
        "num_envs": num_envs,
        "steps_per_rollout": num_steps,
        "repeats": repeats,
        "states": int(active.size),
        "states_with_eavesdropping": int(active.sum()),
        "oracle": {
            "rings": ORACLE[0],
            "angles": ORACLE[1],
            "refine": ORACLE[2],
            "candidates": num_candidates(*ORACLE),
        },
        "grids": rows,
        "static_steps_per_s": speed["static"],
        "fixed_part_steps_per_s": {
            "predicted_slot_only": speed["PredictedSlotOnly"],
            "one_candidate": speed["OneCandidate"],
        },
        "fixed_part_us_per_step": fixed,
    }
    stem = "best_response_quick" if args.quick else "best_response"
    (out / f"{stem}.json").write_text(json.dumps(res, indent=2))
    plot(res, out / f"{stem}.png")
    print(f"wrote {out / stem}.json and .png")
    return res


def plot(res: dict, path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = res["grids"]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for r in rows:
        label = f"{r['rings']}x{r['angles']}{'+r' if r['refine'] else ''}"
        colour = "C3" if r["default"] else "C0"
        ax[0].plot(r["candidates"], r["steps_per_s"], "o", color=colour)
        ax[0].annotate(
            label,
            (r["candidates"], r["steps_per_s"]),
            fontsize=7,
            xytext=(3, 3),
            textcoords="offset points",
        )
        ax[1].errorbar(
            r["candidates"],
            r["ratio_mean"],
            yerr=[[r["ratio_mean"] - r["ratio_p5"]], [0]],
            fmt="o",
            color=colour,
            capsize=3,
        )
        ax[1].annotate(
            label,
            (r["candidates"], r["ratio_mean"]),
            fontsize=7,
            xytext=(3, 3),
            textcoords="offset points",
        )
    ax[0].axhline(
        res["static_steps_per_s"], color="k", ls="--", label="static follower (no best response)"
    )
    ax[0].set(
        xlabel="candidates per step",
        ylabel="env steps / s",
        title=f"cost ({res['num_envs']} envs, red = default)",
    )
    ax[0].legend(fontsize=8)
    ax[1].set(
        xlabel="candidates per step",
        ylabel="E achieved / E of the dense grid",
        title="quality (mean; bar down to the 5th percentile)",
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
