"""Scenario sweep ``num-gus`` (Fig. "throughput under different schemes" (a)): secure
throughput vs number of GUs (10-50) for Ideal PPO, DT-PPO and DT-RPPO. (Panel (b), jamming
power, is ``jaxdt.experiments.jamming``.)

Each point trains the method, deploys the final policy in the real env and averages
over seeds (mean, 95% CI). Ideal PPO trains in the real env, so its GU counts x seeds are one
compiled ``jaxdt.sweep`` (GUs padded to the largest count), at the DT methods' real-interaction
budget and at 100x it; DT-PPO and DT-RPPO at one GU count, every seed, are one batched DT-SLAM
program (the number of GUs fixes shapes, so each count is its own batch), cached on disk.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import jax
import jax.numpy as jnp

import jaxdt
from jaxdt import parallel, rollout, slam, sweep
from jaxdt.experiments import common, plots
from jaxdt.experiments.convergence import LONG, base_config
from jaxdt.rl import ppo


def dt_point(
    cfg: slam.SlamConfig, seeds: int, slots: int, cache_dir=None, lookup_only: bool = False
):
    """DT-PPO and DT-RPPO at one scenario, every seed, in one batched program; each final
    policy deployed for ``slots`` real slots (one vmapped program). -> {method: [per seed
    {metric: mean}]}. Cached under ``cache_dir`` (``common.cached``); the batch in flight
    checkpoints every round there too. ``lookup_only``: None if not cached."""
    compute = (lambda: None) if lookup_only else (lambda: _dt_point(cfg, seeds, slots, cache_dir))
    return common.cached(cache_dir, ("dt_point", cfg, seeds, slots), compute)


def _dt_point(cfg: slam.SlamConfig, seeds: int, slots: int, cache_dir) -> dict:
    res = common.slam_batch(cfg, seeds, slam.DT_METHODS, cache_dir=cache_dir)
    env, params = jaxdt.make("SecureUAV-v0", **cfg.scenario)
    act = ppo.make_policy_act(cfg.ppo_config(cfg.twin_timesteps), env, params)
    stacked = jax.tree.map(lambda a: jnp.stack([a] * len(res)), params)
    keys = jnp.stack([jax.random.PRNGKey(77 + s) for s in res.seeds])
    tr = rollout.deploy_traces_batch(env, stacked, act, res.policy["actor"], keys, slots)
    keys_ = ("secure_throughput", "throughput", "eavesdropped")
    return {
        m: [
            {k: float(tr[k][i].mean()) for k in keys_}
            for i in range(len(res))
            if res.methods[i] == m
        ]
        for m in slam.DT_METHODS
    }


def ideal_sweep(
    cfg: slam.SlamConfig, field: str, values: list, seeds: int, slots: int, cache_dir=None
):
    """Ideal PPO (``SlamConfig.ideal_learner``'s learner and budget) for every value x seed in ONE compiled
    program (``jaxdt.sweep``; GU counts padded), each final policy deployed for ``slots`` real
    slots; cached like the DT runs. -> (deployed stats per metric, the sweep's timings)."""
    pc = cfg.ideal_learner()
    skip = ("total_timesteps", "log_info_keys")
    scfg = sweep.SweepConfig(
        grid={field: values},
        seeds=seeds,
        scenario={**cfg.scenario, "observation": "ideal"},
        total_timesteps=pc.total_timesteps,
        seed=cfg.seed,
        deploy_slots=slots,
        ppo={f.name: getattr(pc, f.name) for f in dataclasses.fields(pc) if f.name not in skip},
    )

    def compute():
        mesh = parallel.make_mesh() if len(jax.devices()) > 1 else None
        # chunk by chunk (a value's seeds each), cached: a killed sweep keeps its finished chunks
        chunks = None if cache_dir is None else pathlib.Path(cache_dir) / "sweep"
        res = sweep.run(scfg, mesh=mesh, log=cfg.log, cache_dir=chunks)
        return {
            "deployed": res["deployed"],
            **{k: res[k] for k in ("compile_s", "run_s", "env_steps")},
        }

    res = common.cached(cache_dir, ("ideal_sweep", scfg), compute)
    return res["deployed"], res


def run(
    name: str, out="runs", quick: bool = False, seeds: int | None = None, cached_only: bool = False
):
    """cached_only (num-gus): no DT-SLAM training; plot the points whose runs are all in the cache
    (a long run in progress, or one that was stopped) and list the missing ones."""
    seeds = seeds or (1 if quick else 5)
    slots = 40 if quick else 200
    folder = common.experiment_dir(out, name, quick)
    base = base_config(quick)
    values = [10, 30] if quick else [10, 20, 30, 40, 50]
    lines = {m: dataclasses.replace(base, method=m) for m in slam.METHODS}
    field, xlabel = "num_gus", "number of GUs"
    metrics = ("secure_throughput",)
    cache = pathlib.Path(out) / ".cache" / (name + ("-quick" if quick else ""))
    result = {
        "values": values,
        "field": field,
        "seeds": seeds,
        "lines": {},
        "per_seed": {},
        "missing": [],
    }
    # Ideal PPO also with LONG x the real-interaction budget: the paper's "upper bound" is a
    # well-trained Ideal PPO, which the equal-budget one is not (see the convergence experiment)
    factor = 2 if quick else LONG
    lines[f"ideal-ppo x{factor}"] = dataclasses.replace(
        base, method="ideal-ppo", ideal_steps=factor * base.rounds * base.deploy_slots
    )
    for label, cfg in lines.items():
        if (
            cfg.method == "ideal-ppo"
        ):  # trains in the real env: every GU count x seed in one compiled sweep
            deployed, res = ideal_sweep(cfg, field, values, seeds, slots, cache)
            result["lines"][label] = {
                m: {"mean": deployed[m]["mean"], "ci95": deployed[m]["ci95"]} for m in metrics
            }
            result["per_seed"][label] = {m: deployed[m]["per_seed"] for m in metrics}
            result.setdefault("ideal_sweeps", {})[label] = {
                "compile_s": res["compile_s"],
                "run_s": res["run_s"],
                "env_steps": res["env_steps"],
                "deployed": deployed,
            }
            continue
        per_value = []
        for v in values:
            c = dataclasses.replace(base, scenario={**base.scenario, field: v})
            point = dt_point(c, seeds, slots, cache, lookup_only=cached_only)
            if point is None:
                result["missing"] += [{"method": label, field: v, "seed": s} for s in range(seeds)]
            per_value.append(None if point is None else point[cfg.method])
        line, raw = {}, {}
        for m in metrics:
            stats = [
                common.mean_ci([r[m] for r in rs]) if rs else (math.nan, math.nan)
                for rs in per_value
            ]
            line[m] = {"mean": [float(a) for a, _ in stats], "ci95": [float(b) for _, b in stats]}
            raw[m] = [None if rs is None else [r[m] for r in rs] for rs in per_value]
        result["lines"][label], result["per_seed"][label] = line, raw
    if result["missing"]:
        print(
            f"[{name}] {len(result['missing'])} runs not in the cache {cache}: their points are left out "
            f"(run without --cached-only to train them)",
            flush=True,
        )
    plots.lines_figure(values, result["lines"], metrics, xlabel, folder / f"{name}.png")
    common.save(folder, name, result)
    return folder
