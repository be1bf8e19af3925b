"""What the figures read off a DT-SLAM run: convergence summaries and the twin's fidelity."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import jaxdt
from jaxdt import rollout
from jaxdt.envs.twin import TwinUAV
from jaxdt.envs.world import arrival_rate, fading_free_gain_db
from jaxdt.rl import ppo
from jaxdt.twin import models


def trailing_mean(y, window: int) -> np.ndarray:
    """mean(y[max(0, i - window + 1) : i + 1]) for every i (no look-ahead, no edge bias)."""
    y = np.asarray(y, float)
    c = np.cumsum(np.concatenate([[0.0], y]))
    i = np.arange(1, len(y) + 1)
    lo = np.maximum(0, i - window)
    return (c[i] - c[lo]) / (i - lo)


def summary(history: dict) -> dict[str, Any]:
    """Final value (mean of the last 3 points) and the interactions after which the curve's
    trailing 3-point mean first reaches 95% of it (NaN if the final value is not positive)."""
    y = np.asarray(history["secure_throughput"], float)
    x = np.asarray(history["interactions"], float)
    smooth = trailing_mean(y, 3)
    final = float(smooth[-1])
    reach = x[np.argmax(smooth >= 0.95 * final)] if final > 0 else float("nan")
    return {"final_secure_throughput": final, "interactions_to_95pct": float(reach)}


def interactions_to_reach(history: dict, level: float, window: int = 3) -> float:
    """First interaction count at which the trailing mean reaches ``level`` (NaN if never)."""
    smooth = trailing_mean(history["secure_throughput"], window)
    hit = smooth >= level
    return (
        float(np.asarray(history["interactions"], float)[np.argmax(hit)])
        if hit.any()
        else float("nan")
    )


def twin_fidelity(run, cfg, slots: int = 200, seed: int = 99) -> dict:
    """How faithful a run's final twin is, per modelled variable and end to end.

    run: a ``slam.SlamRun``. channel: the paper's relative error and the mean |error| (dB) of
    the channel map against the fading-free truth at uniform points; demand: relative error of
    the posterior mean arrival rate vs the true rate averaged over an episode; EA motion: mean
    error (m) of the motion model's one-slot prediction on fresh real slots; secure
    throughput: the same policy deployed for ``slots`` slots in the real env and in the twin
    (same key) -> both means and their relative gap.
    """
    # the env without the world seed, which is data (the params' world): runs of different
    # worlds then share one env and so one compiled deployment (``rollout.deploy_traces``)
    scenario = cfg.scenario_config()
    env, _ = jaxdt.make(
        "SecureUAV-v0", **{k: v for k, v in cfg.scenario.items() if k != "world_seed"}
    )
    params = env.make_params(scenario)
    twin = run.twin
    key = jax.random.PRNGKey(seed)
    pts = jax.random.uniform(key, (1024, 2)) * params.area_size
    true_db = fading_free_gain_db(params.world, pts, params).T  # [Q, P], as the twin's map
    pred_db, _ = models.query_channel(twin.channel, pts)
    true_rate = jnp.mean(
        jax.vmap(lambda t: arrival_rate(params.world, t, params))(
            jnp.arange(env.cfg.episode_length)
        ),
        axis=0,
    )
    act = ppo.make_policy_act(cfg.ppo_config(cfg.twin_timesteps), env, params)
    policy = run.policy["actor"]
    real = rollout.deploy_traces(env, params, act, policy, key, slots)
    twin_env = TwinUAV(env.cfg)
    sim = rollout.deploy_traces(
        twin_env, twin_env.make_params(scenario, twin), act, policy, key, slots
    )
    # EA motion on the real slots just deployed: predict each step from the previous position
    ea_prev = np.concatenate([real["ea_pos"][:1], real["ea_pos"][:-1]])
    pred = jax.vmap(
        lambda e, u, j: models.predict_motion(twin.motion, e, u, params.area_size, j)[0]
    )(jnp.asarray(ea_prev[1:]), jnp.asarray(real["uav_pos"][1:]), jnp.asarray(real["jam"][1:]))
    motion_err = np.linalg.norm(
        np.asarray(ea_prev[1:] + np.asarray(pred)) - real["ea_pos"][1:], axis=1
    )
    r_real, r_twin = float(real["secure_throughput"].mean()), float(sim["secure_throughput"].mean())
    return {
        "channel_relative_error": float(models.relative_error(true_db, pred_db)),
        "channel_mean_abs_db": float(jnp.mean(jnp.abs(true_db - pred_db))),
        "demand_relative_error": float(models.relative_error(true_rate, twin.demand.mean)),
        "ea_motion_mean_error_m": float(motion_err.mean()),
        "secure_throughput_real": r_real,
        "secure_throughput_twin": r_twin,
        "secure_throughput_gap": abs(r_twin - r_real) / max(abs(r_real), 1e-9),
        "throughput_real": float(real["throughput"].mean()),
        "throughput_twin": float(sim["throughput"].mean()),
        "eavesdropped_real": float(real["eavesdropped"].mean()),
        "eavesdropped_twin": float(sim["eavesdropped"].mean()),
    }
