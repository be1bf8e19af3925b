"""Jamming schemes: mode-switching vs fixed-jamming vs no-jamming, each trained with DT-RPPO.

* ``schemes``: cumulative average reward over the slots of a deployment (Fig. "reward in
  different time slots");
* ``uav-throughput``: per-UAV (delivered to the BS) and EA-UAV (intercepted) cumulative average
  throughput, mode-switching vs no-jamming (paper: EA ~2 vs ~3);
* ``trajectories``: trajectories and relay topology of the LE-UAVs and the EA-UAV per scheme.
"""

from __future__ import annotations

import pathlib

import jax
import numpy as np

import jaxdt
from jaxdt import rollout, slam
from jaxdt.experiments import common, plots
from jaxdt.rl import ppo

SCHEMES = ("mode_switching", "fixed_jamming", "no_jamming")


def base_config(quick: bool) -> slam.SlamConfig:
    if quick:
        return slam.SlamConfig(
            rounds=2,
            deploy_slots=30,
            twin_timesteps=3200,
            gp_steps=10,
            grid_size=16,
            ppo={"num_envs": 32, "num_steps": 50, "num_minibatches": 4},
            log=False,
        )
    return slam.SlamConfig(rounds=8, deploy_slots=100, twin_timesteps=100_000)


# (config, seeds, slots) -> traces: schemes, uav-throughput and trajectories share one batch
# (every scheme x seed) when run in one process (`jaxdt reproduce all`).
_TRACES: dict = {}


def train_and_trace(
    base: slam.SlamConfig, seeds: int, slots: int, cache_dir=None
) -> dict[str, list[dict]]:
    """DT-RPPO under every scheme and seed in one batched program (the schemes are data: a
    variant each), then each final policy deployed for ``slots`` real slots (one vmapped
    program). -> {scheme: [traces per seed]}."""
    memo = (repr(base), seeds, slots)
    if memo not in _TRACES:
        variants = [{"jam_scheme": s} for s in SCHEMES]
        res = common.slam_batch(base, seeds, ["dt-rppo"], variants=variants, cache_dir=cache_dir)
        env, _ = jaxdt.make("SecureUAV-v0", **base.scenario)
        params = jax.tree.map(
            lambda *xs: jax.numpy.stack(xs),
            *[env.make_params(base.scenario_config().replace(**v)) for v in res.variants],
        )
        act = ppo.make_policy_act(base.ppo_config(base.twin_timesteps), env, env.default_params)
        keys = jax.numpy.stack([jax.random.PRNGKey(1000 + s) for s in res.seeds])
        tr = rollout.deploy_traces_batch(env, params, act, res.policy["actor"], keys, slots)
        _TRACES[memo] = {
            s: [
                jax.tree.map(lambda a, i=i: a[i], tr)
                for i in range(len(res))
                if res.variants[i]["jam_scheme"] == s
            ]
            for s in SCHEMES
        }
    return _TRACES[memo]


def cumulative_average(x: np.ndarray) -> np.ndarray:
    """[..., T] -> running mean over slots."""
    return np.cumsum(x, axis=-1) / np.arange(1, x.shape[-1] + 1)


def run(name: str, out="runs", quick: bool = False, seeds: int | None = None):
    seeds = seeds or (1 if quick else 5)
    slots = 40 if quick else 200
    folder = common.experiment_dir(out, name, quick)
    base = base_config(quick)
    wanted = SCHEMES if name != "uav-throughput" else ("mode_switching", "no_jamming")
    cache = pathlib.Path(out) / ".cache" / ("schemes" + ("-quick" if quick else ""))
    trained = train_and_trace(base, seeds, slots, cache)
    traces = {s: trained[s] for s in wanted}
    result = {"config": base, "seeds": seeds, "slots": slots}
    if name == "schemes":
        fig, ax = plots.plt.subplots(figsize=(6.5, 4))
        for s, trs in traces.items():
            mean, half = common.mean_ci([cumulative_average(t["reward"]) for t in trs])
            plots.band(ax, np.arange(1, slots + 1), mean, half, s, plots.COLORS[s])
            result[s] = {
                "cumulative_average_reward": mean,
                "ci95": half,
                "final": float(mean[-1]),
                "secure_throughput": float(np.mean([t["secure_throughput"].mean() for t in trs])),
                "jamming_fraction": float(np.mean([t["jam"].mean() for t in trs])),
            }
        ax.set(
            xlabel="time slot",
            ylabel="cumulative average reward",
            title="Jamming schemes (DT-RPPO)",
        )
        ax.legend()
    elif name == "uav-throughput":
        fig, axes = plots.plt.subplots(1, 2, figsize=(11, 4), sharey=True)
        for ax, (s, trs) in zip(axes, traces.items()):
            per_uav = np.stack(
                [cumulative_average(t["per_uav_to_bs"].T) for t in trs]
            )  # [seeds, Z, T]
            ea = np.stack([cumulative_average(t["eavesdropped"]) for t in trs])
            for z in range(per_uav.shape[1]):
                mean, half = common.mean_ci(per_uav[:, z])
                plots.band(ax, np.arange(1, slots + 1), mean, half, f"UAV-{z + 1}")
            mean, half = common.mean_ci(ea)
            plots.band(ax, np.arange(1, slots + 1), mean, half, "EA-UAV", "k")
            ax.set(xlabel="time slot", title=s)
            result[s] = {
                "ea_final": float(mean[-1]),
                "ea_ci95": float(half[-1]),
                "per_uav_final": per_uav[:, :, -1].mean(0),
            }
        axes[0].set_ylabel("cumulative average throughput (Mbit/slot)")
        axes[0].legend()
    else:  # trajectories
        scen = jaxdt.ScenarioConfig().replace(**base.scenario)
        bs, area = np.array([scen.bs_x, scen.bs_y]), scen.area_size
        fig, axes = plots.plt.subplots(1, len(traces), figsize=(5 * len(traces), 5))
        for ax, (s, trs) in zip(np.atleast_1d(axes), traces.items()):
            t = trs[0]
            span = min(slots, 60)
            for z in range(t["uav_pos"].shape[1]):
                p = t["uav_pos"][:span, z]
                ax.plot(p[:, 0], p[:, 1], "-", label=f"UAV-{z + 1}")
                jam = t["jam"][:span, z] > 0
                ax.scatter(p[jam, 0], p[jam, 1], marker="x", s=25, color="k")
            e = t["ea_pos"][:span]
            ax.plot(e[:, 0], e[:, 1], "k--", label="EA-UAV")
            # relay topology at the last slot shown: UAV -> next hop (0 = BS)
            last = t["uav_pos"][span - 1]
            for z, hop in enumerate(t["next_hop"][span - 1]):
                if hop < 0:
                    continue
                dst = bs if hop == 0 else last[hop - 1]
                ax.annotate(
                    "", dst, last[z], arrowprops={"arrowstyle": "->", "color": "tab:purple"}
                )
            ax.plot([bs[0]], [bs[1]], "^", ms=10, color="tab:purple", label="BS")
            ax.set(title=f"{s} (x = jamming)", xlim=(0, area), ylim=(0, area), aspect="equal")
            result[s] = {
                "uav_pos": t["uav_pos"][:span],
                "ea_pos": e,
                "jam": t["jam"][:span],
                "next_hop": t["next_hop"][:span],
            }
        np.atleast_1d(axes)[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(folder / f"{name}.png", dpi=120)
    plots.plt.close(fig)
    common.save(folder, name, result)
    return folder
