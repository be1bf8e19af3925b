"""Fig. "DT improves the learning performance" (a): real secure throughput vs real interactions.

Ideal PPO, DT-PPO and DT-RPPO, each over seeds; curves interpolated onto a common interaction
grid, mean and 95% CI; interactions each method needs to reach 95% of its final value.
"""

from __future__ import annotations

import csv
import dataclasses
import pathlib

import numpy as np

from jaxdt import slam
from jaxdt.experiments import common, metrics, plots

LONG = 100  # the long Ideal PPO run: this many times the DT methods' real-interaction budget


def base_config(quick: bool) -> slam.SlamConfig:
    if quick:
        return slam.SlamConfig(rounds=2, deploy_slots=30, twin_timesteps=3200, gp_steps=10, grid_size=16,
                               ppo={"num_envs": 32, "num_steps": 50, "num_minibatches": 4}, log=False)  # fmt: skip
    return slam.SlamConfig(rounds=10, deploy_slots=100, twin_timesteps=100_000)


def run(name: str, out="runs", quick: bool = False, seeds: int | None = None):
    seeds = seeds or (1 if quick else 5)
    folder = common.experiment_dir(out, name, quick)
    base = base_config(quick)
    cache = pathlib.Path(out) / ".cache" / (name + ("-quick" if quick else ""))
    # DT-PPO and DT-RPPO, every seed, in one batched program (paired: a seed's runs share their
    # world, keys and initial policy); Ideal PPO's seeds in another
    dt = common.slam_batch(base, seeds, slam.DT_METHODS, cache_dir=cache)
    results = {m: [r.history for r in dt.of(m)] for m in slam.DT_METHODS}
    ideal = common.slam_batch(dataclasses.replace(base, method="ideal-ppo"), seeds)
    results["ideal-ppo"] = [r.history for r in ideal.runs()]
    # Ideal PPO at equal real interactions learns little; how many does it need? Train it longer
    # (LONG x the budget) and find where it reaches the DT methods' final throughput.
    factor = 2 if quick else LONG
    long_cfg = dataclasses.replace(base, method="ideal-ppo", ideal_steps=factor * base.rounds * base.deploy_slots)
    longs = [r.history for r in common.slam_batch(long_cfg, seeds).runs()]
    return report(folder, base, results, longs, factor)


def report(folder, base: slam.SlamConfig, results: dict, longs: list, factor: int):
    """Curves, summary, CSV and figure from the per-seed histories (re-runnable on saved runs)."""
    budget = base.rounds * base.deploy_slots * 3
    grid = np.linspace(0, max(max(h["interactions"][-1] for h in hs) for hs in results.values()), 50)
    summary = {}
    curves = {}
    for method, hs in results.items():
        ys = np.stack([np.interp(grid, h["interactions"], h["secure_throughput"]) for h in hs])
        mean, half = common.mean_ci(ys)
        curves[method] = {"mean": mean, "ci95": half}
        s = [metrics.summary(h) for h in hs]
        fin = common.mean_ci([x["final_secure_throughput"] for x in s])
        reach = common.mean_ci([x["interactions_to_95pct"] for x in s])
        summary[method] = {"final_secure_throughput": float(fin[0]), "final_ci95": float(fin[1]),
                           "interactions_to_95pct": float(reach[0]), "interactions_ci95": float(reach[1]),
                           "seeds": len(hs)}  # fmt: skip
    window = max(3, len(longs[0]["interactions"]) // 50)
    own = [float(metrics.trailing_mean(h["secure_throughput"], window)[-1]) for h in longs]
    ideal_long = {"interactions": longs[0]["interactions"][-1], "factor": factor, "window_updates": window,
                  "final_secure_throughput": common.mean_ci(own)[0], "final_ci95": common.mean_ci(own)[1]}  # fmt: skip
    for m in ("dt-rppo", "dt-ppo"):
        level = summary[m]["final_secure_throughput"]
        hits = [metrics.interactions_to_reach(h, level, window) for h in longs]
        ideal_long[f"interactions_to_reach_{m}_final"] = hits  # NaN: never within the long budget
    summary["ideal-ppo-long"] = ideal_long
    common.save(folder, "convergence", {"grid": grid, "curves": curves, "summary": summary, "runs": results,
                                         "config": base, "interaction_budget": budget,
                                         "ideal_long_runs": longs})  # fmt: skip
    with open(folder / "convergence.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["interactions"] + [f"{m}_{k}" for m in curves for k in ("mean", "ci95")])
        for i, x in enumerate(grid):
            w.writerow([x] + [curves[m][k][i] for m in curves for k in ("mean", "ci95")])
    fig, (ax, ax2) = plots.plt.subplots(1, 2, figsize=(13, 4))
    for m, c in curves.items():
        plots.band(ax, grid, c["mean"], c["ci95"], f"{m} (n={summary[m]['seeds']})", plots.COLORS[m])
    ax.set(xlabel="real interactions (UAV reports)", ylabel="real secure throughput (Mbit/slot)",
           title="Convergence: Ideal PPO vs DT-PPO vs DT-RPPO")  # fmt: skip
    ax.legend()
    x_long = np.asarray(longs[0]["interactions"], float)
    y_long = np.stack([metrics.trailing_mean(h["secure_throughput"], window) for h in longs])
    mean, half = common.mean_ci(y_long)
    plots.band(ax2, x_long, mean, half, f"ideal-ppo, {factor}x budget (n={len(longs)})", plots.COLORS["ideal-ppo"])
    for m in ("dt-rppo", "dt-ppo"):
        ax2.axhline(summary[m]["final_secure_throughput"], color=plots.COLORS[m], ls="--",
                    label=f"{m} final after {budget} interactions")  # fmt: skip
    ax2.axvline(budget, color="k", lw=0.8)
    ax2.set(xscale="log", xlabel="real interactions (log)", ylabel="real secure throughput (Mbit/slot)",
            title="How many interactions Ideal PPO needs")  # fmt: skip
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(folder / "convergence.png", dpi=120)
    plots.plt.close(fig)
    for m, s in summary.items():
        if m == "ideal-ppo-long":
            print(f"  ideal-ppo x{s['factor']} budget: final {s['final_secure_throughput']:.3f} ± {s['final_ci95']:.3f}; "
                  f"reaches DT-RPPO's final after {s['interactions_to_reach_dt-rppo_final']} interactions")
            continue
        print(f"  {m:10s} final {s['final_secure_throughput']:.3f} ± {s['final_ci95']:.3f}  "
              f"95% after {s['interactions_to_95pct']:.0f} ± {s['interactions_ci95']:.0f} interactions")
    return folder
