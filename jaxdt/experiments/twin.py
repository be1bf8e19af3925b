"""Fig. "DT evaluation": twin build time and channel-map error vs |M| for GPR, GPR under RPPO
exploration ("GPR w. Robust") and a DNN twin, and the paper's claims about them, decided.

The runs are the convergence experiment's DT-PPO and DT-RPPO batch at the same size and seeds
(``common.slam_batch`` with its cache: after ``jaxdt reproduce convergence`` under the same OUT
nothing is trained again). Seed s is world ``world_seed = s`` for both methods. GPR: the channel
map DT-PPO's deployments fit round by round; GPR w. Robust: DT-RPPO's; DNN: the flax-MLP twin
fitted, per seed and round, on exactly the samples DT-PPO's GPR had after that round (the first
|M| samples of its final buffer in arrival order), so GPR vs DNN at a round is paired on the
same data. Error: mean |true - twin| (dB) of the fading-free channel map at uniform points of
the seed's world (the GPR's per round from the run's history, the DNN's at 4,096 points); the
paper's relative error of each final twin is reported next to it.

Claims, paired over seeds: GPR w. Robust below GPR in error (final round, and the middle one);
the DNN above GPR in error with limited data (round 1). Build times are reported, not decided:
the GPR of every run is fitted in one batched program over fixed-capacity masked buffers, so
its cost depends neither on |M| nor on how the samples are spread, which is what the paper's
runtime claims are about.
"""

from __future__ import annotations

import dataclasses
import pathlib
import time

import jax
import numpy as np

import jaxdt
from jaxdt import slam
from jaxdt.envs.twin import TwinModel
from jaxdt.experiments import claims as claims_lib
from jaxdt.experiments import common, convergence, metrics, plots
from jaxdt.slam.algorithm import scenario_configs
from jaxdt.slam.fit import channel_error_db
from jaxdt.twin import buffer as fusion
from jaxdt.twin import dnn

NAME = "twin"
TWINS = ("GPR", "GPR w. Robust", "DNN")
DNN_STEPS = {"quick": 300, "medium": 2000, "full": 2000}
ERROR_POINTS = 4096


def dnn_errors(buf, sizes, area_size: float, grid: int, real_params, steps: int) -> dict:
    """The DNN twin fitted on the first n samples (arrival order) of ``buf`` for each n of
    ``sizes``: -> {"samples": [K], "fit_s": [K], "channel_error_db": [K]}."""
    X, Y, mask = (np.asarray(a) for a in fusion.as_arrays(buf, lambda p: p.gains_db))
    order = np.argsort(np.where(mask, np.asarray(buf.time), np.iinfo(np.int32).max), kind="stable")
    out = {"samples": [], "fit_s": [], "channel_error_db": []}
    for n in sizes:
        keep = np.zeros_like(mask)
        keep[order[: int(n)]] = True
        keep &= mask
        t0 = time.perf_counter()
        cmap, _ = dnn.fit_channel_map_dnn(X, Y, keep, area_size, grid, num_steps=steps)
        jax.block_until_ready(cmap)
        out["fit_s"].append(time.perf_counter() - t0)
        out["samples"].append(int(keep.sum()))
        twin = TwinModel(channel=cmap, motion=None, demand=None)
        err = channel_error_db(twin, real_params, jax.random.PRNGKey(5), num=ERROR_POINTS)
        out["channel_error_db"].append(float(err))
    return out


def _per_round(values, seeds: int) -> dict:
    """[S, K] per-seed values -> {"mean": [K], "ci95": [K], "values": [S][K]}."""
    v = np.asarray(values, float)
    cis = [claims_lib.ci(v[:, k]) for k in range(v.shape[1])]
    return {
        "mean": [c["mean"] for c in cis],
        "ci95": [c["ci95"] for c in cis],
        "values": v.tolist(),
    }


def claims(err: dict) -> list[dict]:
    """err: {twin: [S, K] channel error (dB) per seed and round}. -> the paired claims."""
    k = np.asarray(err["GPR"]).shape[1]
    out = []
    rounds = sorted({k - 1, (k - 1) // 2}, reverse=True)
    for r in rounds:
        out.append(claims_lib.claim(
            np.asarray(err["GPR w. Robust"])[:, r], np.asarray(err["GPR"])[:, r],
            text=f"GPR w. Robust: lower channel-map error than GPR after round {r + 1}",
            paper="GPR w. Robust more accurate than GPR (its exploration spreads the samples)",
            a="GPR w. Robust", b="GPR", metric=f"channel-map error dB, round {r + 1}",
            direction=-1,
        ))  # fmt: skip
    out.append(claims_lib.claim(
        np.asarray(err["DNN"])[:, 0], np.asarray(err["GPR"])[:, 0],
        text="DNN: higher channel-map error than GPR with limited data (round 1, same samples)",
        paper="under limited data the DNN has significantly higher error than both GPRs",
        a="DNN", b="GPR", metric="channel-map error dB, round 1", direction=+1,
    ))  # fmt: skip
    return out


def run(
    name: str = NAME,
    out="runs",
    quick: bool = False,
    seeds: int | None = None,
    size: str | None = None,
) -> pathlib.Path:
    """Train (or load the convergence batch), fit the DNN twins, decide; write NAME.json/.png."""
    # the convergence experiment's batch and cache (the same arguments as its train_methods)
    run_ = claims_lib.start(name, out, quick, seeds, size, claims_lib.MIN_SEEDS, "convergence")
    size, seeds, folder, cache = run_.size, run_.seeds, run_.folder, run_.cache
    base = convergence.base_config(size=size)
    seed_list = list(range(base.seed, base.seed + seeds))
    res = common.slam_batch(
        base, seeds, slam.DT_METHODS, scenarios=claims_lib.worlds(seed_list), cache_dir=cache
    )
    t_twins = time.perf_counter()
    gpr = {"GPR": res.of("dt-ppo"), "GPR w. Robust": res.of("dt-rppo")}
    assert [r.seed for r in gpr["GPR"]] == seed_list == [r.seed for r in gpr["GPR w. Robust"]]
    env, _ = jaxdt.make("SecureUAV-v0", **base.scenario)
    worlds = scenario_configs(env, base, claims_lib.worlds(seed_list), seeds)
    real = [env.make_params(c) for c in worlds]
    samples = {t: [np.asarray(r.history["samples"]).tolist() for r in rs] for t, rs in gpr.items()}
    err = {t: [np.asarray(r.history["channel_error_db"]) for r in rs] for t, rs in gpr.items()}
    dnn_runs = [
        dnn_errors(r.buffer, s, env.cfg.area_size, base.grid_size, p, DNN_STEPS[size])
        for r, s, p in zip(gpr["GPR"], samples["GPR"], real)
    ]
    samples["DNN"] = [d["samples"] for d in dnn_runs]
    err["DNN"] = [d["channel_error_db"] for d in dnn_runs]
    fidelity = {}
    for t, rs in gpr.items():
        fid = [
            metrics.twin_fidelity(
                r, dataclasses.replace(base, scenario={**base.scenario, "world_seed": r.seed})
            )
            for r in rs
        ]
        fidelity[t] = {k: claims_lib.ci([f[k] for f in fid]) for k in fid[0]}
    walls = {
        "dt-slam": float(sum(np.sum(v) for v in res.timings.values())),
        "twins": time.perf_counter() - t_twins,
    }
    result: dict = {
        "experiment": run_.tag,
        "twins": {
            t: {
                "samples": _per_round(samples[t], seeds),
                "channel_error_db": _per_round(err[t], seeds),
            }
            for t in TWINS
        },
        "build_s": {
            "GPR, every run in one batched fit, per round": np.asarray(res.timings["fit"]).tolist(),
            "DNN, one run, per round": _per_round([d["fit_s"] for d in dnn_runs], seeds)["mean"],
        },
        "fidelity": fidelity,
        "claims": claims(err),
    }
    fig, axes = plots.figure(2, figsize=(12, 4.5))
    for t in TWINS:
        x = result["twins"][t]["samples"]["mean"]
        e = result["twins"][t]["channel_error_db"]
        axes[1].errorbar(x, e["mean"], yerr=e["ci95"], marker="o", capsize=3, label=t)
    axes[0].plot(
        result["twins"]["GPR"]["samples"]["mean"],
        np.asarray(res.timings["fit"]) / len(res),
        "o-",
        label=f"GPR (batched fit of {len(res)} runs / {len(res)})",
    )
    axes[0].plot(
        result["twins"]["DNN"]["samples"]["mean"],
        result["build_s"]["DNN, one run, per round"],
        "o-",
        label=f"DNN ({DNN_STEPS[size]} Adam steps)",
    )
    axes[0].set(xlabel="|M| (mean over seeds)", ylabel="build time per run (s)", title="Runtime")
    axes[1].set(
        xlabel="|M| (mean over seeds)",
        ylabel="channel-map error (dB)",
        title=f"Model mismatch, mean ± 95% CI (n={seeds})",
    )
    for ax in axes:
        ax.legend(fontsize=8)
    plots.save(fig, folder / f"{name}.png", dpi=120)
    config = {
        "size": size,
        "slam": base,
        "dnn_steps": DNN_STEPS[size],
        "error_points": {"GPR": "the run's history (512 points)", "DNN": ERROR_POINTS},
        "worlds": "seed s runs in world_seed = s for both methods",
    }
    return claims_lib.finish(run_, result, config, walls)


__all__ = ["NAME", "TWINS", "claims", "dnn_errors", "run"]
