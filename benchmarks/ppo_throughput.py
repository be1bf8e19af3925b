"""PPO training throughput on SecureUAV-v0 at paper scale: env steps/s, updates included.

    python benchmarks/ppo_throughput.py            # num_envs 16, 64, 256, 1024 (a few minutes)
    python benchmarks/ppo_throughput.py --quick    # num_envs 4, 16 (smoke run)

- ``jit(make_train(...))`` with ``PPOConfig.paper`` (4 epochs, 4 minibatches here so that every
  batch size divides) and ``num_steps`` 50, for each ``num_envs``; steps/s is
  ``total_timesteps / wall time`` of a later call (compile excluded): the best of at least
  ``--repeats`` calls and at least ``MIN_TIME_S`` (2 s) of calls.
- Host devices: the process sees 2 XLA CPU devices
  (``--xla_force_host_platform_device_count=2``); ``jax_1device`` runs on one, ``sharded_2devices``
  is the same learner (same global batch) with ``make_train(mesh=...)`` sharding its envs and
  minibatches over both (gradients all-reduced by XLA).
- The ceiling: the env alone at the same ``num_envs`` (random valid actions, the rollout of
  ``env_throughput.py``), on 1 device and sharded over 2. Training steps/s cannot exceed it: every
  training step is an env step plus the learner's share (policy, GAE, 4 epochs of updates).
- The learner's own cost: the same training on ``FreeEnv``, an env with SecureUAV-v0's
  observation and action spaces and episode length whose step does nothing (zero observation,
  zero reward). Its steps/s is what training would reach if the env were free, so training
  steps/s cannot exceed it either; the dense layers' FLOPs per env step (rollout forward passes
  plus ``num_epochs`` forward+backward passes) are counted from the network shapes.
- Stable-Baselines3 PPO on ``jaxdt.wrappers.GymnasiumEnv(flatten=True)`` (one env, MlpPolicy,
  n_steps 50) if ``import stable_baselines3`` works; otherwise ``"sb3": null`` with the reason.
  SB3 needs torch (a multi-GB install), so it is not a dependency.

Writes benchmarks/results/ppo_throughput.json and .png.
"""

from __future__ import annotations

import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from flax import struct  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import env_throughput  # noqa: E402

import jaxdt  # noqa: E402
from jaxdt.envs.environment import Environment  # noqa: E402
from jaxdt.rl.distributions import make_distribution_head  # noqa: E402
from jaxdt.rl.ppo import PPOConfig, make_train  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
MIN_TIME_S = 2.0  # per timed row: best of as many calls as fit (small batches are noisy)


def ppo_config(num_envs: int, num_steps: int, num_updates: int) -> PPOConfig:
    return PPOConfig.paper(
        num_envs=num_envs,
        num_steps=num_steps,
        num_minibatches=4,
        total_timesteps=num_updates * num_envs * num_steps,
    )


@struct.dataclass
class FreeState:
    time: jax.Array  # [] int32


@struct.dataclass
class FreeParams:
    max_steps_in_episode: jax.Array  # [] int32


class FreeEnv(Environment):
    """``env``'s observation and action spaces and episode length, and a step that does nothing:
    training on it costs the learner alone (policy, sampling, GAE, updates)."""

    def __init__(self, env, env_params):
        self._space = env.action_space(env_params)
        self._obs_space = env.observation_space(env_params)
        self._limit = int(env_params.max_steps_in_episode)

    @property
    def default_params(self):
        return FreeParams(max_steps_in_episode=jnp.int32(self._limit))

    def observation_space(self, params=None):
        return self._obs_space

    def step_env(self, key, state, action, params):
        obs = jnp.zeros(self._obs_space.shape, jnp.float32)
        return obs, FreeState(time=state.time + 1), jnp.float32(0.0), jnp.array(False), {}

    def reset_env(self, key, params):
        return jnp.zeros(self._obs_space.shape, jnp.float32), FreeState(time=jnp.int32(0))

    def action_space(self, params=None):
        return self._space


def dense_flops_per_step(
    obs_dim: int, param_size: int, hidden: tuple[int, ...], epochs: int
) -> int:
    """Multiply-add FLOPs of the actor and critic dense layers per env step: one forward pass of
    each in the rollout, then per epoch a forward pass, the weight gradients (as many FLOPs) and
    the activation gradients (the same less the first layer's, whose input is data)."""
    flops = 0
    for out in (param_size, 1):  # actor head, critic head
        widths = [obs_dim, *hidden, out]
        layers = [a * b for a, b in zip(widths[:-1], widths[1:])]
        forward = 2 * sum(layers)
        backward = forward + (forward - 2 * layers[0])
        flops += forward + epochs * (forward + backward)
    return flops


def sgemm_gflops(n: int = 2000, calls: int = 5) -> float:
    """This machine's large-matrix float32 matmul rate (NumPy's BLAS, all cores): the peak the
    dense layers' small matmuls are compared against."""
    import numpy as np

    a = np.random.default_rng(0).random((n, n), np.float32)
    a @ a  # warm-up
    t = time.perf_counter()
    for _ in range(calls):
        a @ a
    return calls * 2 * n**3 / (time.perf_counter() - t) / 1e9


def best_time(fn, args, repeats: int, min_time_s: float) -> tuple[float, float]:
    """(compile + first call, best of the later calls) in seconds: at least ``repeats`` calls and
    at least ``min_time_s`` of them in all, so that a 0.1 s small-batch call is not one sample."""
    t = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t
    best, _ = env_throughput.best_of(lambda: jax.block_until_ready(fn(*args)), repeats, min_time_s)
    return first, best


def time_jax(env, env_params, num_envs, num_steps, num_updates, repeats, min_time_s) -> dict:
    cfg = ppo_config(num_envs, num_steps, num_updates)
    train = jax.jit(make_train(cfg, env, env_params))
    first, best = best_time(train, (jax.random.PRNGKey(0),), repeats, min_time_s)
    steps = cfg.num_updates * cfg.batch_size
    return {
        "num_envs": num_envs,
        "num_updates": cfg.num_updates,
        "env_steps": steps,
        "compile_and_first_s": first,
        "run_s": best,
        "steps_per_s": steps / best,
        "updates_per_s": cfg.num_updates / best,
    }


def time_sharded(env, env_params, num_envs, num_steps, num_updates, repeats, min_time_s):
    """The same learner (same global batch) with its envs and minibatches sharded over 2 host
    devices: ``make_train(mesh=...)``, gradients all-reduced by XLA."""
    from jaxdt import parallel

    devices = jax.devices()
    if len(devices) < 2 or num_envs % 2:
        return None
    cfg = ppo_config(num_envs, num_steps, num_updates)
    train = jax.jit(make_train(cfg, env, env_params, mesh=parallel.make_mesh(devices[:2])))
    first, best = best_time(train, (jax.random.PRNGKey(0),), repeats, min_time_s)
    steps = cfg.num_updates * cfg.batch_size
    return {
        "num_envs": num_envs,
        "env_steps": steps,
        "compile_and_first_s": first,
        "run_s": best,
        "steps_per_s": steps / best,
    }


def time_sb3(num_steps: int, total_timesteps: int) -> tuple[dict | None, str]:
    try:
        import stable_baselines3  # noqa: F401
    except ImportError as e:
        return None, f"stable_baselines3 not importable ({e}); it needs torch, not installed here"
    from stable_baselines3 import PPO

    from jaxdt.wrappers import GymnasiumEnv  # lazily: only this branch needs gymnasium

    env = GymnasiumEnv("SecureUAV-v0", seed=0, flatten=True)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=num_steps,
        batch_size=num_steps // 2 if num_steps % 2 == 0 else num_steps,
        n_epochs=4,
        gamma=0.95,
        learning_rate=1e-4,
        clip_range=0.1,
        policy_kwargs={"net_arch": [64, 64]},
        device="cpu",
        verbose=0,
        seed=0,
    )
    model.learn(num_steps)  # warm-up (jit of the env step, torch init)
    t = time.perf_counter()
    model.learn(total_timesteps, reset_num_timesteps=False)
    elapsed = time.perf_counter() - t
    return {
        "num_envs": 1,
        "env_steps": total_timesteps,
        "run_s": elapsed,
        "steps_per_s": total_timesteps / elapsed,
        "stable_baselines3": stable_baselines3.__version__,
    }, "SB3 PPO, MlpPolicy [64, 64], 1 env (GymnasiumEnv flatten=True), torch on CPU"


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    rows = result["jax_1device"]
    ax.plot(
        [r["num_envs"] for r in rows],
        [r["steps_per_s"] for r in rows],
        "o-",
        label="jaxdt PPO, 1 device",
    )
    two = [r for r in result["sharded_2devices"] if r]
    if two:
        ax.plot(
            [r["num_envs"] for r in two],
            [r["steps_per_s"] for r in two],
            "s--",
            label="envs sharded over 2 host devices",
        )
    ceiling = result.get("env_alone") or []
    if ceiling:
        ax.plot(
            [c["num_envs"] for c in ceiling],
            [c.get("sharded", c["one_device"]) for c in ceiling],
            "k^:",
            label="the env alone, sharded (random actions): the ceiling",
        )
    free = result.get("learner_alone") or []
    if free:
        ax.plot(
            [c["num_envs"] for c in free],
            [c.get("sharded", c["one_device"]) for c in free],
            "v:",
            color="C2",
            label="the learner alone (a free env), sharded: the other ceiling",
        )
    ax.axhline(100_000, color="C3", lw=0.8, ls="--", label="target: 100k training steps/s")
    if result["sb3"]:
        ax.axhline(result["sb3"]["steps_per_s"], color="gray", ls=":", label="SB3 PPO, 1 env")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("num_envs")
    ax.set_ylabel("env steps/s (PPO updates included)")
    ax.set_title(f"PPO training throughput, SecureUAV-v0, num_steps {result['num_steps']}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--num-envs", type=int, nargs="*")
    parser.add_argument("--num-steps", type=int, default=50)
    parser.add_argument("--num-updates", type=int, default=None)
    parser.add_argument("--repeats", type=int, default=None)
    parser.add_argument("--no-sb3", action="store_true")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)

    num_envs = args.num_envs or ([4, 16] if args.quick else [16, 64, 256, 1024])
    num_updates = args.num_updates or (1 if args.quick else 2)
    repeats = args.repeats or (1 if args.quick else 2)
    min_time = 0.0 if args.quick else MIN_TIME_S
    env, env_params = jaxdt.make("SecureUAV-v0")  # the paper's scale: 30 GUs, 3 UAVs
    devices = jax.devices()

    free_env = FreeEnv(env, env_params)
    free_params = free_env.default_params
    cfg0 = ppo_config(num_envs[0], args.num_steps, num_updates)
    flops = dense_flops_per_step(
        env.observation_space(env_params).shape[0],
        make_distribution_head(env.action_space(env_params)).param_size,
        cfg0.hidden_sizes,
        cfg0.num_epochs,
    )
    peak = sgemm_gflops()
    print(
        f"dense layers: {flops / 1e6:.3f} MFLOP per env step; this machine's sgemm peak "
        f"{peak:.0f} GFLOP/s, so >= {flops / peak / 1e3:.1f} us per env step",
        flush=True,
    )

    rows, two, env_only, learner = [], [], [], []
    for n in num_envs:
        row = time_jax(env, env_params, n, args.num_steps, num_updates, repeats, min_time)
        print(
            f"[1 device] num_envs {n:5d}: {row['steps_per_s']:10.0f} steps/s "
            f"(run {row['run_s']:.2f} s, compile+first {row['compile_and_first_s']:.1f} s)",
            flush=True,
        )
        rows.append(row)
        r2 = time_sharded(env, env_params, n, args.num_steps, num_updates, repeats, min_time)
        if r2:
            print(
                f"[2 devices, sharded] num_envs {n:5d}: {r2['steps_per_s']:10.0f} steps/s",
                flush=True,
            )
        two.append(r2)
        one = env_throughput.time_jax(
            env, env_params, n, args.num_steps, devices[:1], min_time_s=min_time
        )
        ceiling = {"num_envs": n, "one_device": one}
        row["share_of_env_ceiling"] = row["steps_per_s"] / one
        if r2:
            ceiling["sharded"] = env_throughput.time_jax(
                env, env_params, n, args.num_steps, devices[:2], min_time_s=min_time
            )
            r2["share_of_env_ceiling"] = r2["steps_per_s"] / ceiling["sharded"]
        env_only.append(ceiling)
        print(
            f"[env alone]  num_envs {n:5d}: {ceiling['one_device']:10.0f} steps/s on 1 device"
            + (f", {ceiling['sharded']:10.0f} sharded" if r2 else "")
            + f" -> training runs at {row['share_of_env_ceiling']:.0%} of the env's own speed",
            flush=True,
        )
        free = {"num_envs": n}
        free["one_device"] = time_jax(
            free_env, free_params, n, args.num_steps, num_updates, repeats, min_time
        )["steps_per_s"]
        free_two = time_sharded(
            free_env, free_params, n, args.num_steps, num_updates, repeats, min_time
        )
        if free_two:
            free["sharded"] = free_two["steps_per_s"]
        best_free = max(free["one_device"], free.get("sharded", 0.0))
        free["dense_gflops_per_s"] = best_free * flops / 1e9
        learner.append(free)
        print(
            f"[learner alone, free env] num_envs {n:5d}: {free['one_device']:10.0f} steps/s on 1 "
            f"device"
            + (f", {free['sharded']:10.0f} sharded" if free_two else "")
            + f" (dense layers at {free['dense_gflops_per_s']:.0f} GFLOP/s)",
            flush=True,
        )

    if args.no_sb3:
        sb3, sb3_note = None, "skipped (--no-sb3)"
    else:
        sb3, sb3_note = time_sb3(args.num_steps, args.num_steps * (4 if args.quick else 20))
    print(f"[sb3] {sb3['steps_per_s']:.0f} steps/s" if sb3 else f"[sb3] null: {sb3_note}")

    result = {
        "benchmark": "ppo_throughput",
        "quick": args.quick,
        "env": "SecureUAV-v0",
        "scenario": {"num_gus": env.cfg.num_gus, "num_uavs": env.cfg.num_uavs}
        if hasattr(env, "cfg")
        else None,
        "num_steps": args.num_steps,
        "ppo": {
            "preset": "PPOConfig.paper",
            "num_epochs": cfg0.num_epochs,
            "num_minibatches": cfg0.num_minibatches,
        },
        "timing": "steps_per_s = total env steps / wall time of a later call (compile "
        f"excluded), best of >= {repeats} calls and >= {min_time} s of calls per row; includes "
        "rollouts, GAE and all gradient steps",
        "jax_1device": rows,
        "sharded_2devices": two,
        "env_alone": env_only,
        "learner_alone": learner,
        "learner_note": "training on FreeEnv: SecureUAV-v0's spaces and episode length, a step "
        "that does nothing; the learner's own ceiling",
        "dense_flops_per_env_step": flops,
        "sgemm_gflops_per_s": peak,
        "devices_note": "jax_1device: device 0 of 2 forced host devices; sharded_2devices: the "
        "same learner with make_train(mesh=2 devices), envs and minibatches sharded",
        "sb3": sb3,
        "sb3_note": sb3_note,
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "jax": jax.__version__,
            "backend": jax.default_backend(),
            "devices": [str(d) for d in jax.devices()],
            "xla_flags": os.environ.get("XLA_FLAGS", ""),
        },
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "ppo_throughput.json").write_text(json.dumps(result, indent=2) + "\n")
    plot(result, args.out / "ppo_throughput.png")
    print(f"wrote {args.out / 'ppo_throughput.json'} and .png")
    return result


if __name__ == "__main__":
    main()
