"""Jamming schemes: mode switching vs fixed jamming vs no jamming, each trained with DT-RPPO,
and the paper's claims about them, decided.

* ``schemes``: cumulative average reward over the slots of a deployment (Fig. "reward in
  different time slots"); the claims: mode switching above fixed jamming and above no jamming
  (reward per slot), and the EA-UAV intercepting less under mode switching than without jamming;
* ``uav-throughput``: per-UAV (delivered to the BS) and EA-UAV (intercepted) cumulative average
  throughput, mode switching vs no jamming (paper: EA ~2 vs ~3 Mbit/slot);
* ``trajectories``: trajectories and relay topology of the LE-UAVs and the EA-UAV per scheme.

Every scheme trains on every seed in ONE batched program (the scheme is data: a variant each;
seed s is world ``world_seed = s``, keys and initial policy for all three), so a scheme's
difference at a seed is paired. Every number in a table or claim is the held-out evaluation
(``claims.evaluate``: E episodes from ``heldout_key(seed)`` in the real env of the seed's world
under the run's scheme, greedy and sampled). The figures' curves are one deployment per seed
from the same held-out key, sampled actions (labelled so). The three names share one training
(and its cache) in a process and across processes.
"""

from __future__ import annotations

import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxdt
from jaxdt import evaluation, provenance, rollout, slam, stats
from jaxdt.experiments import claims as claims_lib
from jaxdt.experiments import common, convergence, plots

SCHEMES = ("mode_switching", "fixed_jamming", "no_jamming")
SCHEMES_FIGURES = ("schemes", "uav-throughput", "trajectories")  # the names this module runs
SHORT = {"mode_switching": "MS", "fixed_jamming": "FJ", "no_jamming": "NJ"}
METRICS = ("reward", "secure_throughput", "eavesdropped", "throughput")
# slots of the figures' one deployment per seed
SLOTS = {"quick": 20, "medium": 200, "full": 200}


def base_config(quick: bool = False, size: str | None = None) -> slam.SlamConfig:
    """The DT-RPPO run of each size: full: 8 rounds x 100 slots, 100k twin steps per round;
    medium: 5 rounds x 100 slots, 30k twin steps per round (the convergence experiment's medium
    size); quick: CI-sized, one round (a smaller learner too). ``size`` wins over ``quick``."""
    size = claims_lib.check_size(size or ("quick" if quick else "full"))
    if size != "full":  # the convergence experiment's quick and medium runs, as they are
        return convergence.base_config(size=size)
    return slam.SlamConfig(rounds=8, deploy_slots=100, twin_timesteps=100_000)


# (config, seeds, size) -> the trained, evaluated and traced batch: schemes, uav-throughput and
# trajectories share it when run in one process (`jaxdt reproduce all`)
_RUNS: dict = {}


def batch(base: slam.SlamConfig, seeds: int, cache_dir=None, schemes=SCHEMES) -> slam.SlamResult:
    """DT-RPPO under each of ``schemes`` x every seed in one batched program (seed s in world
    s; scheme-major, then seed), checkpointed every round under ``cache_dir``: the training that
    schemes, schemes-budget and heads evaluate (heads reads schemes' cache)."""
    seed_list = list(range(base.seed, base.seed + seeds))
    return common.slam_batch(
        base,
        seeds,
        ["dt-rppo"],
        scenarios=claims_lib.worlds(seed_list),
        variants=[{"jam_scheme": s} for s in schemes],
        cache_dir=cache_dir,
    )


def train_and_evaluate(
    base: slam.SlamConfig,
    seeds: int,
    size: str,
    cache_dir=None,
    schemes=SCHEMES,
    metrics=METRICS,
) -> dict:
    """DT-RPPO under each of ``schemes`` and every seed (one batched program, checkpointed every
    round under ``cache_dir``), then the held-out evaluation of every final policy and one
    held-out deployment of ``SLOTS[size]`` slots each (one vmapped program each). The
    ``schemes-budget`` experiment runs it for two schemes at each budget. ``metrics``: "reward"
    and the env's info keys that the evaluation reports.

    -> {"seeds": [S], "eval": {scheme: {metric: {mode: [S]}}}, "traces": {scheme: [per seed]},
    "jamming": {scheme: {mode: [S, Z]}}, "entropy": {scheme: [S][rounds]}, "wall_s": {"dt-slam",
    "eval"}}."""
    schemes, metrics = tuple(schemes), tuple(metrics)
    memo = (repr(base), seeds, size, schemes, metrics)
    if memo in _RUNS:
        return _RUNS[memo]
    seed_list = list(range(base.seed, base.seed + seeds))
    res = batch(base, seeds, cache_dir, schemes)
    t0 = time.perf_counter()
    actor = res.policy["actor"]
    ev = claims_lib.evaluate(
        base,
        base.twin_learner(),
        base.observation,
        actor,
        res.seeds,
        size,
        variants=res.variants,
        metrics=metrics,
    )
    env, params = claims_lib.real_params(base, base.observation, res.seeds, res.variants)
    acts = evaluation.acts_for(env, env.default_params, base.twin_learner())
    keys = jnp.stack([evaluation.heldout_key(int(s)) for s in res.seeds])
    tr = rollout.deploy_traces_batch(env, params, acts["sampled"], actor, keys, SLOTS[size])
    # who jams, per UAV, in both modes: the diagnostic of mode switching's mode head
    greedy = rollout.deploy_traces_batch(env, params, acts["greedy"], actor, keys, SLOTS[size])
    jam = {"greedy": greedy["jam"].mean(axis=1), "sampled": tr["jam"].mean(axis=1)}  # [R, Z]
    per_run = {m: claims_lib.values(ev, m) for m in metrics}
    out = {"seeds": seed_list, "eval": {}, "traces": {}, "jamming": {}, "entropy": {}}
    for s in schemes:
        idx = [i for i in range(len(res)) if res.variants[i]["jam_scheme"] == s]
        assert [res.seeds[i] for i in idx] == seed_list  # variant-major, then seed: paired
        out["eval"][s] = {
            m: {mode: [per_run[m][mode][i] for i in idx] for mode in evaluation.MODES}
            for m in metrics
        }
        out["traces"][s] = [jax.tree.map(lambda a, i=i: a[i], tr) for i in idx]
        out["jamming"][s] = {mode: jam[mode][idx] for mode in evaluation.MODES}
        # the twin policy's entropy at the end of each round, [S, rounds]
        out["entropy"][s] = np.asarray(res.history["twin_entropy"])[idx].tolist()
    out["wall_s"] = {
        "dt-slam": float(sum(np.sum(v) for v in res.timings.values())),
        "eval": time.perf_counter() - t0,
    }
    _RUNS[memo] = out
    return out


def jamming_summary(jam: dict) -> dict:
    """Who jams: {mode: [S, Z] fraction of a held-out deployment's slots each UAV jams} ->
    {mode: {"per_uav": [Z] mean over seeds, "per_uav_sorted": [Z] mean of each seed's UAVs sorted
    from most to least jamming (which UAV jams differs by seed), "uavs_jamming_per_slot": mean,
    "values": [S, Z]}}."""
    out = {}
    for mode, v in jam.items():
        v = np.asarray(v, float)
        out[mode] = {
            "per_uav": v.mean(0).tolist(),
            "per_uav_sorted": np.sort(v, axis=1)[:, ::-1].mean(0).tolist(),
            "uavs_jamming_per_slot": float(v.sum(1).mean()),
            "values": v.tolist(),
        }
    return out


def cumulative_average(x: np.ndarray) -> np.ndarray:
    """[..., T] -> running mean over slots."""
    return np.cumsum(x, axis=-1) / np.arange(1, x.shape[-1] + 1)


def claims(ev: dict) -> list[dict]:
    """The paper's scheme claims, each a paired difference over seeds, greedy and sampled."""
    out = []
    for mode in evaluation.MODES:
        for other in ("fixed_jamming", "no_jamming"):
            out.append(
                claims_lib.claim(
                    ev["mode_switching"]["reward"][mode],
                    ev[other]["reward"][mode],
                    text=f"mode switching above {other.replace('_', ' ')} ({mode})",
                    paper="mode switching best; fixed and no jamming comparable",
                    a="mode_switching",
                    b=other,
                    metric=f"reward per slot ({mode}, held-out)",
                    direction=+1,
                )
            )
    for mode in evaluation.MODES:
        out.append(
            claims_lib.claim(
                ev["mode_switching"]["eavesdropped"][mode],
                ev["no_jamming"]["eavesdropped"][mode],
                text=f"EA-UAV intercepts less under mode switching than no jamming ({mode})",
                paper="EA-UAV ~2 vs ~3 Mbit/slot (mode switching vs no jamming)",
                a="mode_switching",
                b="no_jamming",
                metric=f"eavesdropped Mbit/slot ({mode}, held-out)",
                direction=-1,
                paper_fraction=-1.0 / 3.0,
            )
        )
    return out


def comparable(ev: dict) -> list[dict]:
    """The paper's "fixed jamming and no jamming achieve comparable performance": the paired
    difference FJ - NJ of reward per slot, with its CI (no direction: a CI that includes 0
    agrees, one that excludes it does not, and its width says how comparable "comparable" was
    measured to be)."""
    out = []
    for mode in evaluation.MODES:
        d = claims_lib.claim(
            ev["fixed_jamming"]["reward"][mode],
            ev["no_jamming"]["reward"][mode],
            text=f"fixed jamming and no jamming comparable ({mode})",
            paper="comparable",
            a="fixed_jamming",
            b="no_jamming",
            metric=f"reward per slot ({mode}, held-out)",
            direction=+1,
        )
        lo, hi = d["diff_mean"] - (d["diff_ci95"] or 0.0), d["diff_mean"] + (d["diff_ci95"] or 0.0)
        d["verdict"] = "ci includes 0" if lo <= 0.0 <= hi else "ci excludes 0"
        out.append(d)
    return out


def run(
    name: str = "schemes",
    out="runs",
    quick: bool = False,
    seeds: int | None = None,
    size: str | None = None,
    association: str = "per_gu",
) -> pathlib.Path:
    """Train (or resume), evaluate and write NAME.json and NAME.png; ``schemes`` also decides the
    claims. ``association``: ``ScenarioConfig.association`` of every scheme (as in
    ``convergence.run``). -> the folder."""
    t_start = time.perf_counter()
    size = claims_lib.check_size(size or ("quick" if quick else "full"))
    seeds = seeds or (2 if size == "quick" else claims_lib.MIN_SEEDS)
    base = claims_lib.with_association(base_config(size=size), association)
    name_tag = claims_lib.tag(name, "default", size, association)
    folder = common.experiment_dir(out, name_tag, False)
    cache = pathlib.Path(out) / ".cache" / claims_lib.tag("schemes", "default", size, association)
    trained = train_and_evaluate(base, seeds, size, cache)
    ev, traces = trained["eval"], trained["traces"]
    wanted = SCHEMES if name != "uav-throughput" else ("mode_switching", "no_jamming")
    slots = SLOTS[size]
    episodes, length = claims_lib.EVAL[size]
    config = {
        "size": size,
        "association": association,
        "slam": base,
        "twin_learner": base.twin_learner(),
        "evaluation": {
            "episodes": episodes,
            "episode_length": length or base.scenario_config().episode_length,
            "key": "evaluation.heldout_key(seed)",
            "env": "the real env of the seed's world under the run's scheme",
        },
        "figure": f"one deployment of {slots} slots per seed from heldout_key(seed), sampled",
        "worlds": "seed s runs in world_seed = s for every scheme",
    }
    result: dict = {"experiment": name_tag, "eval_metric": "reward"}
    result["methods"] = {
        s: {
            "eval": claims_lib.eval_entry(ev[s]["reward"]),
            "per_seed": {"seeds": trained["seeds"], **ev[s]["reward"]},
            **{m: claims_lib.eval_entry(ev[s][m]) for m in METRICS if m != "reward"},
            "jamming_fraction_figure": float(np.mean([t["jam"].mean() for t in traces[s]])),
            "jamming_per_uav": jamming_summary(trained["jamming"][s]),
        }
        for s in wanted
    }
    if name == "schemes":
        result["claims"] = claims(ev)
        result["other_differences"] = comparable(ev)
        fig, (ax,) = plots.figure(1, figsize=(6.5, 4))
        for s in wanted:
            mean, half = stats.mean_ci(
                np.stack([cumulative_average(t["reward"]) for t in traces[s]])
            )
            plots.band(ax, np.arange(1, slots + 1), mean, half, s, plots.COLORS[s])
            result["methods"][s]["figure"] = {"cumulative_average_reward": mean, "ci95": half}
        ax.set(
            xlabel="time slot",
            ylabel="cumulative average reward",
            title=f"Jamming schemes (DT-RPPO), one held-out deployment per seed (n={seeds})",
        )
        ax.legend()
    elif name == "uav-throughput":
        fig, axes = plots.figure(2, figsize=(11, 4))
        for ax, s in zip(axes, wanted):
            per_uav = np.stack([cumulative_average(t["per_uav_to_bs"].T) for t in traces[s]])
            ea = np.stack([cumulative_average(t["eavesdropped"]) for t in traces[s]])
            for z in range(per_uav.shape[1]):
                mean, half = stats.mean_ci(per_uav[:, z])
                plots.band(ax, np.arange(1, slots + 1), mean, half, f"UAV-{z + 1}")
            mean, half = stats.mean_ci(ea)
            plots.band(ax, np.arange(1, slots + 1), mean, half, "EA-UAV", "k")
            ax.set(xlabel="time slot", ylabel="cumulative average throughput (Mbit/slot)")
            ax.set_title(f"{s}: one held-out deployment per seed (n={seeds})")
            ax.legend(fontsize=8)
            result["methods"][s]["figure"] = {
                "ea_final": float(mean[-1]),
                "ea_ci95": float(half[-1]),
                "per_uav_final": per_uav[:, :, -1].mean(0),
            }
    else:  # trajectories
        scen = jaxdt.ScenarioConfig().replace(**base.scenario)
        bs, area = np.array([scen.bs_x, scen.bs_y]), scen.area_size
        fig, axes = plots.figure(len(wanted), figsize=(5 * len(wanted), 5))
        for ax, s in zip(np.atleast_1d(axes), wanted):
            t = traces[s][0]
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
            ax.set(xlabel="x (m)", ylabel="y (m)", xlim=(0, area), ylim=(0, area), aspect="equal")
            ax.set_title(f"{s}, seed {trained['seeds'][0]} (x = jamming)")
            ax.legend(fontsize=7)
            result["methods"][s]["figure"] = {
                "uav_pos": t["uav_pos"][:span],
                "ea_pos": e,
                "jam": t["jam"][:span],
                "next_hop": t["next_hop"][:span],
            }
    plots.save(fig, folder / f"{name}.png", dpi=120)
    walls = dict(trained["wall_s"])
    total = time.perf_counter() - t_start
    result["wall_s_by_part"] = walls
    result["wall_s_this_process"] = total
    wall = sum(walls.values()) + max(0.0, total - sum(walls.values()))
    result = provenance.stamp(result, config, seeds, wall)
    common.save(folder, name, result)
    if "claims" in result:
        claims_lib.print_claims(result)
    return folder
