"""Ideal PPO: PPO trained directly in the real environment with ideal observations (the true
GU queues and rates), every env step costing Z real interactions. The paper's upper bound.

Seeds are one program: ``jax.vmap`` of the learner over PRNG keys (and per-seed scenario data).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

import jaxdt
from jaxdt.rl import ppo
from jaxdt.slam.algorithm import SlamResult, _print, _stack, scenario_configs
from jaxdt.slam.config import SlamConfig

_CACHE: dict = {}


def run_batch(
    cfg: SlamConfig, num_seeds: int = 1, scenarios: Sequence[dict] | None = None
) -> SlamResult:
    """Ideal PPO for seeds ``cfg.seed + s``, s < num_seeds, with ``cfg.ideal_learner()``.

    history: ``interactions`` [U] (env steps x Z after each update), ``secure_throughput``
    [S, U] (the training rollouts' mean); ``timings["train"]``: [1] wall seconds.
    """
    t0 = time.perf_counter()
    env, _ = jaxdt.make("SecureUAV-v0", **cfg.policy_scenario)  # "ideal", whatever the scenario's
    scen = scenario_configs(env, cfg, scenarios, num_seeds, {"observation": cfg.observation})
    params = _stack([env.make_params(c) for c in scen])
    pcfg = cfg.ideal_learner()
    key = (env, pcfg)
    if key not in _CACHE:
        _CACHE[key] = jax.jit(jax.vmap(ppo.make_train(pcfg, env, env.default_params)))
    keys = jnp.stack([jax.random.PRNGKey(cfg.seed + s) for s in range(num_seeds)])
    out = _CACHE[key](keys, params)
    z = env.cfg.num_uavs
    steps = np.asarray(out["metrics"]["timesteps"])[0]
    st = np.asarray(out["metrics"]["secure_throughput"])
    wall = time.perf_counter() - t0
    _print(
        cfg,
        f"[ideal-ppo x{num_seeds}] {int(steps[-1] * z)} interactions: real secure throughput "
        f"{st[:, -1].mean():.3f} Mbit/slot (mean of {num_seeds})",
    )
    return SlamResult(
        config=cfg,
        methods=["ideal-ppo"] * num_seeds,
        seeds=[cfg.seed + s for s in range(num_seeds)],
        history={"interactions": (steps * z).astype(np.int64), "secure_throughput": st},
        timings={"train": np.asarray([wall])},
        policy=out["train_state"].params,
        wall_s=wall,
        variants=[{}] * num_seeds,
    )


__all__ = ["run_batch"]
