"""Shared pieces of the experiments: seeds -> mean and 95% CI, deploying a policy, run folders."""

from __future__ import annotations

import json
import pathlib
from collections.abc import Callable
from typing import Any

import jax

import jaxdt
from jaxdt import provenance, rollout, runs, slam, stats
from jaxdt.rl import ppo

mean_ci = stats.mean_ci  # the experiments' seeds -> mean and 95% CI (scipy's t)


# (config, seeds, methods, scenarios) -> SlamResult: experiments run in one process (`jaxdt
# reproduce all`) share the DT-SLAM batches they have in common (convergence and twin train the
# same DT-PPO/DT-RPPO seeds).
_SLAM_RUNS: dict = {}


def slam_batch(
    cfg: slam.SlamConfig,
    seeds: int,
    methods=None,
    scenarios=None,
    cache_dir=None,
    variants=None,
    kappas=None,
) -> slam.SlamResult:
    """``slam.run(cfg, seeds, methods, scenarios, variants=, kappas=)``: one batched program for
    every seed, method, kappa and variant, memoised within the process. With ``cache_dir`` the
    batch checkpoints every round under it and a stopped experiment resumes the batch in flight
    from its last round."""
    what = (
        repr(cfg),
        seeds,
        None if methods is None else tuple(methods),
        repr(scenarios),
        repr(variants),
    )
    if kappas is not None:  # a batch without kappas keeps the key it always had
        what = (*what, tuple(float(k) for k in kappas))
    if what not in _SLAM_RUNS:
        kwargs = {}
        if (
            cache_dir is not None
            and cfg.method != "ideal-ppo"
            and (methods is None or "ideal-ppo" not in methods)
        ):
            ckpt = pathlib.Path(cache_dir) / f"slam-{cache_key(what)}"
            kwargs = {"checkpoint_dir": ckpt, "resume": slam.has_checkpoint(ckpt)}
        if variants is not None:
            kwargs["variants"] = variants
        if kappas is not None:
            kwargs["kappas"] = list(kappas)
        _SLAM_RUNS[what] = slam.run(cfg, seeds, methods, scenarios, **kwargs)
    return _SLAM_RUNS[what]


# the model code's fingerprint lives in jaxdt.provenance (jaxdt.sweep, a layer below, keys its
# chunk cache by it too); re-exported here, where ``cache_key`` looks it up at call time
_MODEL_CODE = provenance.MODEL_CODE
_NOT_MODEL_CODE = provenance.NOT_MODEL_CODE
model_fingerprint = provenance.model_fingerprint
model_fingerprint()  # fixed at import, alongside the model code this process runs


def cache_key(what: Any) -> str:
    """The cache entry's name: ``repr(what)`` under this process's model code."""
    return provenance.cache_key(what, model_fingerprint())


def cached(
    cache_dir: pathlib.Path | None, what: Any, compute: Callable[[], dict | None]
) -> dict | None:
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


def evaluate_run(
    cfg: slam.SlamConfig, checkpoint: pathlib.Path, slots: int = 200, seed: int = 123
) -> dict:
    """Deploy a saved run's policy in the real env (fresh key) and summarise it."""
    env, params = jaxdt.make("SecureUAV-v0", **cfg.policy_scenario)
    pcfg = cfg.ppo_config(cfg.twin_timesteps)
    actor, critic, _ = ppo.make_actor_critic(pcfg, env, params)
    _, st = env.reset(jax.random.PRNGKey(0), params)
    like = ppo.init_actor_critic(jax.random.PRNGKey(0), actor, critic, env.get_obs(st, params))
    policy = runs.load_params(checkpoint, like)
    act = ppo.make_policy_act(pcfg, env, params)
    tr = rollout.deploy_traces(env, params, act, policy["actor"], jax.random.PRNGKey(seed), slots)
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
