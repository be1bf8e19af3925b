"""PPO on gymnax environments nobody here wrote, and its speed against a minimal PPO.

    python benchmarks/ppo_gymnax.py            # full: ~10 min on 2 CPU cores
    python benchmarks/ppo_gymnax.py --quick    # a smoke run (small budgets, fewer seeds)

- CartPole-v1, 5e5 steps, 5 seeds in one vmapped compile: the claim is a final mean episode
  return >= 475 (mean over the last 10 updates) for at least 4 of 5 seeds.
- Acrobot-v1, 16 envs, 5e5 steps, 3 seeds.
- Pendulum-v1 (continuous, tanh-squashed Gaussian), 2e5 steps, 3 seeds.
- Speed: the same CartPole and Acrobot runs with ``minimal_ppo`` below, a single-function
  discrete PPO in the PureJaxRL style with the same hyperparameters (one optimiser, no
  truncation bootstrap, no hooks). We report wall time (compile + run, and run alone, the
  fastest of three interleaved runs, and its process CPU time) and the ratio ours / minimal;
  the target is <= 1.2.

Writes benchmarks/results/ppo_gymnax.json and ppo_gymnax.png (learning curves).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings
from pathlib import Path

import distrax
import flax.linen as nn
import gymnax
import jax
import jax.numpy as jnp
import numpy as np
import optax

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxdt.rl.ppo import PPOConfig, make_train  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"


# --- the speed baseline: a minimal discrete PPO ----------------------------------------------------
class MinimalActorCritic(nn.Module):
    """Two tanh MLP branches (policy logits, value), orthogonal init as in ours."""

    num_actions: int

    @nn.compact
    def __call__(self, x):
        def dense(n, gain):
            return nn.Dense(n, kernel_init=nn.initializers.orthogonal(gain))

        pi = nn.tanh(dense(64, np.sqrt(2))(x))
        pi = dense(self.num_actions, 0.01)(nn.tanh(dense(64, np.sqrt(2))(pi)))
        v = nn.tanh(dense(64, np.sqrt(2))(x))
        v = dense(1, 1.0)(nn.tanh(dense(64, np.sqrt(2))(v)))
        return distrax.Categorical(logits=pi), v.squeeze(-1)


def minimal_ppo(cfg: PPOConfig, env, env_params):
    """PureJaxRL-style PPO: done = terminated or truncated ends the bootstrap; one Adam."""
    n_envs, n_steps = cfg.num_envs, cfg.num_steps
    n_updates, n_mb = cfg.num_updates, cfg.num_minibatches
    net = MinimalActorCritic(env.action_space(env_params).n)

    def lr(count):
        return cfg.actor_lr * (1.0 - (count // (cfg.num_epochs * n_mb)) / n_updates)

    tx = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(lr, eps=1e-5))

    def train(key):
        key, k_net, k_env = jax.random.split(key, 3)
        obs, env_state = jax.vmap(env.reset, (0, None))(jax.random.split(k_env, n_envs), env_params)
        params = net.init(k_net, obs[0])
        opt_state = tx.init(params)

        def update(carry, _):
            params, opt_state, env_state, obs, ep_ret, key = carry

            def step(c, _):
                env_state, obs, ep_ret, key = c
                key, k_a, k_s = jax.random.split(key, 3)
                pi, v = net.apply(params, obs)
                a = pi.sample(seed=k_a)
                nobs, env_state, r, term, trunc, _ = jax.vmap(env.step, (0, 0, 0, None))(
                    jax.random.split(k_s, n_envs), env_state, a, env_params
                )
                done = jnp.logical_or(term, trunc)
                ret = ep_ret + r
                out = (obs, a, pi.log_prob(a), v, r, done, jnp.where(done, ret, 0.0))
                return (env_state, nobs, jnp.where(done, 0.0, ret), key), out

            (env_state, obs, ep_ret, key), traj = jax.lax.scan(
                step, (env_state, obs, ep_ret, key), None, n_steps
            )
            t_obs, t_a, t_logp, t_v, t_r, t_done, t_ret = traj
            _, last_v = net.apply(params, obs)

            def gae_step(c, x):
                adv, next_v = c
                done, v, r = x
                delta = r + cfg.gamma * next_v * (1 - done) - v
                adv = delta + cfg.gamma * cfg.gae_lambda * (1 - done) * adv
                return (adv, v), adv

            _, adv = jax.lax.scan(
                gae_step, (jnp.zeros_like(last_v), last_v), (t_done, t_v, t_r), reverse=True
            )
            target = adv + t_v

            def loss_fn(params, b):
                obs, a, logp_old, v_old, adv, target = b
                pi, v = net.apply(params, obs)
                v_clip = v_old + jnp.clip(v - v_old, -cfg.clip_eps, cfg.clip_eps)
                v_loss = 0.5 * jnp.maximum((v - target) ** 2, (v_clip - target) ** 2).mean()
                ratio = jnp.exp(pi.log_prob(a) - logp_old)
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                pg = jnp.minimum(
                    ratio * adv, jnp.clip(ratio, 1 - cfg.clip_eps, 1 + cfg.clip_eps) * adv
                )
                return -pg.mean() + cfg.vf_coef * v_loss - cfg.ent_coef * pi.entropy().mean()

            def epoch(c, _):
                params, opt_state, key = c
                key, k = jax.random.split(key)
                batch = (t_obs, t_a, t_logp, t_v, adv, target)
                batch = jax.tree.map(lambda x: x.reshape(n_steps * n_envs, *x.shape[2:]), batch)
                perm = jax.random.permutation(k, n_steps * n_envs)
                mbs = jax.tree.map(lambda x: x[perm].reshape(n_mb, -1, *x.shape[1:]), batch)

                def mb_step(c, b):
                    params, opt_state = c
                    grads = jax.grad(loss_fn)(params, b)
                    updates, opt_state = tx.update(grads, opt_state)
                    return (optax.apply_updates(params, updates), opt_state), None

                (params, opt_state), _ = jax.lax.scan(mb_step, (params, opt_state), mbs)
                return (params, opt_state, key), None

            (params, opt_state, key), _ = jax.lax.scan(
                epoch, (params, opt_state, key), None, cfg.num_epochs
            )
            n_done = t_done.sum()
            mean_ret = t_ret.sum() / jnp.maximum(n_done, 1)
            return (params, opt_state, env_state, obs, ep_ret, key), (mean_ret, n_done)

        carry = (params, opt_state, env_state, obs, jnp.zeros(n_envs), key)
        _, (mean_ret, n_done) = jax.lax.scan(update, carry, None, n_updates)
        return {"episode_return": mean_ret, "episodes": n_done}

    return train


def first_episode(counts) -> list[int]:
    """Per seed, the first update in which an episode finished."""
    return [int(np.argmax(np.cumsum(c) > 0)) for c in np.asarray(counts)]


def carried_forward(returns: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """[seeds, updates] per-update means with the last value carried over updates with none."""
    out = np.array(returns, dtype=np.float64)
    for s in range(out.shape[0]):
        last = 0.0
        for u in range(out.shape[1]):
            last = out[s, u] = out[s, u] if counts[s, u] > 0 else last
    return out


# --- measuring ------------------------------------------------------------------------------------
def timed(trains: dict, keys, repeats: int) -> dict:
    """Compile each ``train`` once, then run them in turn ``repeats`` times (interleaved, so that
    load from other processes hits both alike). -> {name: (outputs, compile_s, run_s, cpu_s)}
    with the fastest run's wall and process-CPU seconds."""
    compiled, compile_s, runs = {}, {}, {name: [] for name in trains}
    for name, train in trains.items():
        t0 = time.perf_counter()
        compiled[name] = jax.jit(jax.vmap(train)).lower(keys).compile()
        compile_s[name] = time.perf_counter() - t0
    outs = {}
    for _ in range(repeats):
        for name, fn in compiled.items():
            t0, c0 = time.perf_counter(), time.process_time()
            outs[name] = jax.block_until_ready(fn(keys))
            runs[name].append((time.perf_counter() - t0, time.process_time() - c0))
    return {
        name: (
            outs[name],
            compile_s[name],
            min(r[0] for r in runs[name]),
            min(r[1] for r in runs[name]),
        )
        for name in trains
    }


def random_return(env, env_params, episodes: int = 64) -> float:
    """Mean return of the uniform policy (one episode per env, to its first end)."""
    space = env.action_space(env_params)
    limit = int(env_params.max_steps_in_episode)

    def episode(key):
        obs, state = env.reset(key, env_params)

        def step(c, k):
            state, ret, alive = c
            k_a, k_s = jax.random.split(k)
            _, state, r, term, trunc, _ = env.step(k_s, state, space.sample(k_a), env_params)
            return (state, ret + alive * r, alive * (1 - jnp.logical_or(term, trunc))), None

        (_, ret, _), _ = jax.lax.scan(step, (state, 0.0, 1.0), jax.random.split(key, limit))
        return ret

    keys = jax.random.split(jax.random.PRNGKey(123), episodes)
    return float(jax.jit(jax.vmap(episode))(keys).mean())


def run_env(name, cfg, seeds, repeats, with_minimal, target=None):
    env, env_params = gymnax.make(name)
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    print(
        f"== {name}: {cfg.total_timesteps} steps x {seeds} seeds, {cfg.num_envs} envs", flush=True
    )
    trains = {"ours": make_train(cfg, env, env_params)}
    if with_minimal:
        trains["minimal"] = minimal_ppo(cfg, env, env_params)
    timings = timed(trains, keys, repeats)
    out, c_ours, r_ours, cpu_ours = timings["ours"]
    curve = np.asarray(out["metrics"]["episode_return"], np.float64)
    final = curve[:, -10:].mean(axis=1)
    res = {
        "config": {k: getattr(cfg, k) for k in cfg.__dataclass_fields__},
        "seeds": seeds,
        "random_policy_return": random_return(env, env_params),
        "final_return_per_seed": final.round(2).tolist(),
        "final_return_definition": "mean of the per-update mean episode return, last 10 updates",
        "ours": {
            "compile_s": c_ours,
            "run_s": r_ours,
            "run_cpu_s": cpu_ours,
            "total_s": c_ours + r_ours,
        },
        "timesteps": np.asarray(out["metrics"]["timesteps"][0]).tolist(),
        "curve_ours": curve.round(2).tolist(),
        "first_update_with_episode_ours": first_episode(out["metrics"]["episodes"]),
    }
    if target is not None:
        res["target"] = target
        res["seeds_reaching_target"] = int((final >= target).sum())
        smoothed = [np.convolve(c, np.ones(10) / 10, "valid") for c in curve]
        res["first_timestep_10update_mean_reaches_target"] = [
            int(res["timesteps"][int(np.argmax(c >= target)) + 9]) if (c >= target).any() else None
            for c in smoothed
        ]
    print(f"   ours: final {final.round(1)} | compile {c_ours:.1f}s run {r_ours:.1f}s", flush=True)
    if with_minimal:
        mout, c_min, r_min, cpu_min = timings["minimal"]
        mcurve = carried_forward(np.asarray(mout["episode_return"]), np.asarray(mout["episodes"]))
        res["minimal"] = {
            "compile_s": c_min,
            "run_s": r_min,
            "run_cpu_s": cpu_min,
            "total_s": c_min + r_min,
            "final_return_per_seed": mcurve[:, -10:].mean(axis=1).round(2).tolist(),
        }
        res["curve_minimal"] = mcurve.round(2).tolist()
        res["first_update_with_episode_minimal"] = first_episode(mout["episodes"])
        res["ratio_total_ours_over_minimal"] = (c_ours + r_ours) / (c_min + r_min)
        res["ratio_run_ours_over_minimal"] = r_ours / r_min
        res["ratio_run_cpu_ours_over_minimal"] = cpu_ours / cpu_min
        print(
            f"   minimal: final {mcurve[:, -10:].mean(axis=1).round(1)} | compile {c_min:.1f}s "
            f"run {r_min:.1f}s | ours/minimal: total {res['ratio_total_ours_over_minimal']:.2f}, "
            f"run {res['ratio_run_ours_over_minimal']:.2f}, "
            f"run CPU {res['ratio_run_cpu_ours_over_minimal']:.2f}",
            flush=True,
        )
    return res


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(5 * len(results), 3.8))
    for ax, (name, res) in zip(np.atleast_1d(axes), results.items()):
        steps = np.asarray(res["timesteps"])
        for label, color in (("ours", "C0"), ("minimal", "C1")):
            if f"curve_{label}" not in res:
                continue
            curves = np.asarray(res[f"curve_{label}"], np.float64)
            for c, first in zip(curves, res[f"first_update_with_episode_{label}"]):
                c[:first] = np.nan  # no episode finished yet: nothing to show
            for c in curves:
                ax.plot(steps, c, color=color, alpha=0.25, lw=0.8)
            with warnings.catch_warnings():  # all-NaN columns before any episode ended
                warnings.simplefilter("ignore", RuntimeWarning)
                mean = np.nanmean(curves, axis=0)
            ax.plot(steps, mean, color=color, lw=2, label=f"{label} (mean of {len(curves)})")
        ax.axhline(res["random_policy_return"], color="gray", ls=":", label="random policy")
        if "target" in res:
            ax.axhline(res["target"], color="k", ls="--", lw=0.8, label=f"target {res['target']}")
        ax.set_title(name)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("episode return")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small budgets, 2 seeds, 1 timing run")
    parser.add_argument("--out", type=Path, default=RESULTS / "ppo_gymnax.json")
    args = parser.parse_args(argv)
    q = args.quick
    repeats = 1 if q else 3
    pendulum = PPOConfig(
        total_timesteps=50_000 if q else 200_000,
        num_envs=16,
        num_steps=256,
        num_epochs=10,
        num_minibatches=32,
        gamma=0.9,
        actor_lr=1e-3,
        critic_lr=1e-3,
        ent_coef=0.0,
        vf_clip_eps=0.0,
        reward_scale=0.1,
    )
    t0 = time.perf_counter()
    results = {
        "CartPole-v1": run_env(
            "CartPole-v1",
            PPOConfig(total_timesteps=50_000 if q else 500_000),
            2 if q else 5,
            repeats,
            True,
            target=475.0,
        ),
        "Acrobot-v1": run_env(
            "Acrobot-v1",
            PPOConfig(total_timesteps=50_000 if q else 500_000, num_envs=16),
            2 if q else 3,
            repeats,
            True,
        ),
        "Pendulum-v1": run_env("Pendulum-v1", pendulum, 2 if q else 3, repeats, False),
    }
    summary = {
        "command": "python benchmarks/ppo_gymnax.py" + (" --quick" if q else ""),
        "quick": q,
        "total_wall_s": time.perf_counter() - t0,
        "machine": {
            "jax": jax.__version__,
            "backend": jax.default_backend(),
            "devices": [str(d) for d in jax.devices()],
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
        },
        "results": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=1))
    plot(results, args.out.with_suffix(".png"))
    print(f"wrote {args.out} and {args.out.with_suffix('.png')} in {summary['total_wall_s']:.0f}s")
    return summary


if __name__ == "__main__":
    main()
