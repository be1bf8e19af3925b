"""Scenario sweeps (Fig. "throughput under different schemes"):

* ``num-gus``: secure throughput vs number of GUs (10-50) for Ideal PPO, DT-PPO and DT-RPPO;
* ``jamming-power``: BS and EA-UAV throughput vs jamming power (18-30 dBm), fixed-jamming vs
  mode-switching (DT-RPPO), with no-jamming as the reference.
Each point: train, deploy the final policy in the real env, average over seeds (mean, 95% CI).
"""

from __future__ import annotations

import dataclasses

import jax

import jaxdt
from jaxdt import slam
from jaxdt.experiments import common, plots
from jaxdt.experiments.convergence import base_config


def final_deployment(cfg: slam.SlamConfig, slots: int) -> dict:
    hist = slam.run(cfg)
    obs = "ideal" if cfg.method == "ideal-ppo" else "partial"
    env, params = jaxdt.make("SecureUAV-v0", observation=obs, **cfg.scenario)
    act = common.make_policy_fn(env, params, cfg.ppo_config(cfg.twin_timesteps))
    tr = common.deploy_traces(env, params, act, hist["policy"]["actor"], jax.random.PRNGKey(77 + cfg.seed), slots)
    return {k: float(tr[k].mean()) for k in ("secure_throughput", "throughput", "eavesdropped")}


def run(name: str, out="runs", quick: bool = False, seeds: int | None = None):
    seeds = seeds or (1 if quick else 5)
    slots = 40 if quick else 200
    folder = common.experiment_dir(out, name, quick)
    base = base_config(quick)
    if name == "num-gus":
        values = [10, 30] if quick else [10, 20, 30, 40, 50]
        lines = {m: dataclasses.replace(base, method=m) for m in slam.METHODS}
        field, xlabel = "num_gus", "number of GUs"
        metrics = ("secure_throughput",)
    else:
        values = [18.0, 30.0] if quick else [18.0, 21.0, 24.0, 27.0, 30.0]
        lines = {s: dataclasses.replace(base, scenario={"jam_scheme": s})
                 for s in ("fixed_jamming", "mode_switching", "no_jamming")}  # fmt: skip
        field, xlabel = "jamming_power_dbm", "jamming power (dBm)"
        metrics = ("throughput", "eavesdropped")
    result = {"values": values, "field": field, "seeds": seeds, "lines": {}}
    for label, cfg in lines.items():
        per_value = []
        for v in values:
            c = dataclasses.replace(cfg, scenario={**cfg.scenario, field: v})
            per_value.append([final_deployment(s, slots) for s in common.seed_configs(c, seeds)])
        result["lines"][label] = {
            m: {"mean": common.mean_ci([[r[m] for r in rs] for rs in per_value], axis=1)[0],
                "ci95": common.mean_ci([[r[m] for r in rs] for rs in per_value], axis=1)[1]}
            for m in metrics
        }  # fmt: skip
    fig, axes = plots.plt.subplots(1, len(metrics), figsize=(6 * len(metrics), 4), squeeze=False)
    for ax, m in zip(axes[0], metrics):
        for label, line in result["lines"].items():
            ax.errorbar(values, line[m]["mean"], yerr=line[m]["ci95"], marker="o", capsize=3, label=label,
                        color=plots.COLORS.get(label))  # fmt: skip
        ax.set(xlabel=xlabel, ylabel=f"{m.replace('_', ' ')} (Mbit/slot)")
        ax.legend()
    fig.tight_layout()
    fig.savefig(folder / f"{name}.png", dpi=120)
    plots.plt.close(fig)
    common.save(folder, name, result)
    return folder
