"""Fig. "DT evaluation": twin build time and channel-map error vs |M| for GPR, GPR under RPPO
exploration ("GPR w. Robust") and a DNN twin.

GPR: the fusion buffers DT-PPO's deployments fill; GPR w. Robust: DT-RPPO's (kappa > 0 steers the
UAVs to where the twin is unsure); DNN: the flax-MLP twin fitted on nested subsets of DT-PPO's
final buffer. Error: mean |true - twin| (dB) of the fading-free channel over uniform points, and
the paper's relative error.
"""

from __future__ import annotations

import dataclasses
import pathlib
import time

import jax
import numpy as np

import jaxdt
from jaxdt import slam
from jaxdt.experiments import common, metrics, plots
from jaxdt.experiments.convergence import base_config
from jaxdt.slam.fit import channel_error_db
from jaxdt.twin import buffer as fusion


def dnn_curve(buf, sizes, area_size: float, grid: int, real_params, quick: bool) -> dict:
    from jaxdt.envs.twin import TwinModel
    from jaxdt.twin import dnn

    X, Y, mask = (np.asarray(a) for a in fusion.as_arrays(buf, lambda p: p.gains_db))
    order = np.argsort(np.where(mask, np.asarray(buf.time), np.iinfo(np.int32).max), kind="stable")
    out = {"samples": [], "fit_s": [], "channel_error_db": []}
    for n in sizes:
        keep = np.zeros_like(mask)
        keep[order[:n]] = True
        keep &= mask
        t0 = time.perf_counter()
        cmap, _ = dnn.fit_channel_map_dnn(
            X, Y, keep, area_size, grid, num_steps=300 if quick else 2000
        )
        jax.block_until_ready(cmap)
        out["fit_s"].append(time.perf_counter() - t0)
        out["samples"].append(int(keep.sum()))
        twin = TwinModel(channel=cmap, motion=None, demand=None)
        out["channel_error_db"].append(
            float(channel_error_db(twin, real_params, jax.random.PRNGKey(5)))
        )
    return out


def run(name: str, out="runs", quick: bool = False, seeds: int | None = None):
    seeds = seeds or (1 if quick else 5)
    folder = common.experiment_dir(out, name, quick)
    base = base_config(quick)
    curves = {}
    buffers = []
    fidelity = {}
    res = common.slam_batch(
        base,
        seeds,
        slam.DT_METHODS,
        cache_dir=pathlib.Path(out) / ".cache" / ("convergence" + ("-quick" if quick else "")),
    )
    for label, method in (("GPR", "dt-ppo"), ("GPR w. Robust", "dt-rppo")):
        cfg = dataclasses.replace(base, method=method)
        rs = res.of(method)
        fid = [metrics.twin_fidelity(r, cfg, slots=40 if quick else 200) for r in rs]
        fidelity[label] = {
            k: {
                "mean": float(common.mean_ci([f[k] for f in fid])[0]),
                "ci95": float(common.mean_ci([f[k] for f in fid])[1]),
            }
            for k in fid[0]
        }
        if method == "dt-ppo":
            buffers = [r.buffer for r in rs]
        curves[label] = {
            k: np.mean([r.history[k] for r in rs], axis=0)
            for k in ("samples", "fit_s", "channel_error_db")
        }
    env, real_params = jaxdt.make("SecureUAV-v0", **base.scenario)
    sizes = [int(s) for s in curves["GPR"]["samples"]]
    d = [
        dnn_curve(b, sizes, env.cfg.area_size, base.grid_size, real_params, quick) for b in buffers
    ]
    curves["DNN"] = {
        k: np.mean([x[k] for x in d], axis=0) for k in ("samples", "fit_s", "channel_error_db")
    }
    fig, axes = plots.plt.subplots(1, 2, figsize=(11, 4))
    for label, c in curves.items():
        axes[0].plot(c["samples"], np.asarray(c["fit_s"]) / 60.0, "o-", label=label)
        axes[1].plot(c["samples"], c["channel_error_db"], "o-", label=label)
    axes[0].set(xlabel="|M|", ylabel="build time (min)", title="Runtime")
    axes[1].set(xlabel="|M|", ylabel="channel-map error (dB)", title="Model mismatch")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(folder / f"{name}.png", dpi=120)
    plots.plt.close(fig)
    common.save(
        folder, name, {"curves": curves, "fidelity": fidelity, "seeds": seeds, "config": base}
    )
    for label, f in fidelity.items():
        print(
            f"  {label}: channel rel. error {f['channel_relative_error']['mean']:.3f}, secure throughput "
            f"real {f['secure_throughput_real']['mean']:.3f} vs twin {f['secure_throughput_twin']['mean']:.3f}"
        )
    return folder
