"""Shared pieces of the experiments: seeds -> mean and 95% CI, deploying a policy, run folders."""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import pathlib
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import jaxdt
from jaxdt import runs, slam
from jaxdt.rl import ppo

# two-sided 95% Student-t critical values by degrees of freedom (scipy is not a run-time dep)
_T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262,
        10: 2.228, 12: 2.179, 15: 2.131, 20: 2.086, 30: 2.042}  # fmt: skip


def t95(dof: int) -> float:
    if dof <= 0:
        return math.nan
    keys = sorted(_T95)
    for k in keys:
        if dof <= k:
            return _T95[k]
    return 1.96


def mean_ci(values, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean and 95% CI half-width over ``axis`` (seeds): t_{n-1} * sd / sqrt(n); 0 for one seed."""
    v = np.asarray(values, float)
    n = v.shape[axis]
    mean = v.mean(axis=axis)
    if n < 2:
        return mean, np.zeros_like(mean)
    half = t95(n - 1) * v.std(axis=axis, ddof=1) / math.sqrt(n)
    return mean, half


# repr(SlamConfig) -> history: experiments run in one process (`jaxdt reproduce all`) share the
# DT-SLAM runs they have in common (convergence and twin train the same DT-PPO/DT-RPPO seeds).
_SLAM_RUNS: dict = {}


def slam_run(cfg: slam.SlamConfig) -> dict:
    """``slam.run(cfg)``, memoised within the process; returns a shallow copy (callers pop keys)."""
    key = repr(cfg)
    if key not in _SLAM_RUNS:
        _SLAM_RUNS[key] = slam.run(cfg)
    return dict(_SLAM_RUNS[key])


# the modules whose code decides a run's numbers; a cached result is reused only while they are
# unchanged. The experiments' own code (deployment, seeds, sweeps) counts too; only plots.py, which
# draws cached numbers and never computes them, is left out so that restyling a figure keeps the cache.
_MODEL_CODE = (
    "config.py", "physics.py", "rng.py", "slam.py", "sweep.py", "parallel.py", "envs", "rl", "twin",
    "experiments",
)  # fmt: skip
_NOT_MODEL_CODE = ("experiments/plots.py",)


@functools.cache  # once per process, when the code it describes has just been imported
def model_fingerprint() -> str:
    """sha256 of the source files that decide a run's numbers (the model, twin and learners)."""
    root = pathlib.Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for part in _MODEL_CODE:
        for f in sorted((root / part).rglob("*.py")) if (root / part).is_dir() else [root / part]:
            if f.relative_to(root).as_posix() in _NOT_MODEL_CODE:
                continue
            h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:16]


model_fingerprint()  # fixed at import, alongside the model code this process runs


def cache_key(what: Any) -> str:
    """The cache entry's name: ``repr(what)`` under this process's model code."""
    return hashlib.sha256(f"{model_fingerprint()}|{what!r}".encode()).hexdigest()[:24]


def cached(cache_dir: pathlib.Path | None, what: Any, compute: Callable[[], dict | None]) -> dict | None:
    """``compute()``, stored as JSON under ``cache_dir`` keyed by ``repr(what)`` and the model code's
    fingerprint: a long experiment that is stopped resumes where it was, and a changed model
    never reuses stale numbers. ``cache_dir=None``: no cache."""
    if cache_dir is None:
        return compute()
    path = pathlib.Path(cache_dir) / f"{cache_key(what)}.json"
    if path.is_file():
        return json.loads(path.read_text())["result"]
    result = compute()
    if result is None:  # a lookup that missed: nothing to store
        return None
    path.parent.mkdir(parents=True, exist_ok=True)
    # atomic: a killed run never leaves a half-written entry
    runs.write_text_atomic(path, json.dumps({"what": repr(what), "result": result}))
    return result


def seed_configs(cfg: slam.SlamConfig, seeds: int) -> list[slam.SlamConfig]:
    return [dataclasses.replace(cfg, seed=cfg.seed + s) for s in range(seeds)]


def make_policy_fn(env, params, pcfg: ppo.PPOConfig, deterministic: bool = False):
    """-> act(policy_actor_params, obs, key) -> env action (sampled, or the mode if deterministic)."""
    actor, _, head = ppo.make_actor_critic(pcfg, env, params)

    def act(actor_params, obs, key):
        dist = actor.apply(actor_params, obs)
        raw = dist.mode() if deterministic else dist.sample(seed=key)
        return head.to_action(raw)

    return act


def deploy_traces(env, params, act, actor_params, key, slots: int) -> dict:
    """Run a policy in an env for ``slots`` slots (auto-reset) and record what the figures need.

    -> dict of arrays [slots, ...]: uav_pos [Z, 2], ea_pos [2], jam [Z], next_hop F-index [Z],
    sent [Z], delivered, eavesdropped, secure_throughput, reward, per_uav_to_bs [Z], leak [].
    """
    from jaxdt.envs import actions

    def slot(state, k):
        after, new, out, extras, action, _ = slam.real_slot(env, params, act, actor_params, state, k)
        dec = actions.decode(action, params)
        rec = {
            "uav_pos": new.uav_pos,
            "ea_pos": new.ea_pos,
            "jam": dec.jam,
            "next_hop": jnp.argmax(dec.phi, axis=1) - (jnp.sum(dec.phi, axis=1) == 0),
            "sent": out.sent,
            "per_uav_to_bs": out.sent * dec.phi[:, 0],
            "collected_per_uav": jnp.sum(out.collected, axis=0),
            **{k: extras[k] for k in ("throughput", "eavesdropped", "secure_throughput", "reward")},
        }
        return after, rec

    _, state = env.reset(key, params)
    run_fn = jax.jit(lambda s, k: jax.lax.scan(slot, s, jax.random.split(k, slots)))
    _, traces = run_fn(state, jax.random.fold_in(key, 1))
    return jax.tree.map(np.asarray, traces)


def evaluate_run(cfg: slam.SlamConfig, checkpoint: pathlib.Path, slots: int = 200, seed: int = 123) -> dict:
    """Deploy a saved run's policy in the real env (fresh key) and summarise it."""
    obs_kind = "ideal" if cfg.method == "ideal-ppo" else "partial"
    env, params = jaxdt.make("SecureUAV-v0", observation=obs_kind, **cfg.scenario)
    pcfg = cfg.ppo_config(cfg.twin_timesteps)
    actor, critic, _ = ppo.make_actor_critic(pcfg, env, params)
    _, st = env.reset(jax.random.PRNGKey(0), params)
    like = ppo.init_actor_critic(jax.random.PRNGKey(0), actor, critic, env.get_obs(st, params))
    policy = runs.load_params(checkpoint, like)
    act = make_policy_fn(env, params, pcfg)
    tr = deploy_traces(env, params, act, policy["actor"], jax.random.PRNGKey(seed), slots)
    return {
        "slots": slots,
        "secure_throughput": float(tr["secure_throughput"].mean()),
        "throughput": float(tr["throughput"].mean()),
        "eavesdropped": float(tr["eavesdropped"].mean()),
        "jamming_fraction": float(tr["jam"].mean()),
        "secure_throughput_per_slot": tr["secure_throughput"].tolist(),
    }


def experiment_dir(out: str | pathlib.Path, name: str, quick: bool) -> pathlib.Path:
    return runs.new_run_dir(out, f"{name}{'-quick' if quick else ''}")


def save(folder: pathlib.Path, name: str, result: Any) -> pathlib.Path:
    runs.write_json(folder / f"{name}.json", result)
    return folder / f"{name}.json"
