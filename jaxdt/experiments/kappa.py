"""RPPO given its chance: DT-RPPO at a grid of kappa values, with the bonus on the reward's scale,
under the default (mode-blind) EA-motion GP and the mode-aware one; where the bonus helps.

The paper's DT-RPPO adds kappa * c to the twin's reward (27), c the GP predictive variance (26),
and reports +8.6% secure throughput over DT-PPO. Two things stood in its way here: kappa's
meaning depended on the GPs' units (c is a standardised variance), and the EA-motion GP could not
see who jams, so the twin could not show how the EA-UAV reacts to the leaders' modes, the
mismatch RPPO is meant to find. This experiment runs

- ``bonus_scale="reward"`` ([I-22]): bonus = kappa * r_ref * c / c_ref, r_ref the standard
  deviation of the last deployment's real rewards, c_ref the twins' prior variance, so kappa = 1
  makes a state the twin knows nothing about worth one standard deviation of the real reward;
- ``KAPPAS[size]``: kappa = 0 is DT-PPO (the same program, a zero bonus), the others DT-RPPO;
- both EA-motion GPs: ``blind`` (its inputs: the EA's position and the LE-UAVs' offsets, the
  default) and ``modes`` (also the LE-UAVs' jamming indicators, ``motion_modes=True``, [I-23]).

Every kappa and seed of one GP variant is ONE batched program (kappa is data); the two variants
are two programs (the mode inputs change the GP's input dimension). Seed s is world
``world_seed = s``, keys and initial policy in every run, so every difference at a seed is
paired, across kappas and across the GP variants. Every number is the held-out evaluation
(``claims.evaluate``: E episodes from ``heldout_key(seed)`` in the real env, greedy and sampled).
Claims: each kappa > 0 against kappa = 0 under each GP (secure throughput, the paper's +8.6% as
the effect size for the seeds needed); other differences: mode-aware minus mode-blind at each
kappa. A stopped run resumes: each batch checkpoints every round under ``OUT/.cache/<tag>``.
"""

from __future__ import annotations

import dataclasses
import pathlib
import time

import numpy as np

from jaxdt import evaluation, provenance, runs, slam
from jaxdt.experiments import claims as claims_lib
from jaxdt.experiments import common, convergence, plots

# kappa = 0 first: DT-PPO, the baseline of every claim; the others on the reward scale [I-22]
KAPPAS = {"quick": (0.0, 1.0), "medium": (0.0, 0.3, 1.0, 3.0), "full": (0.0, 0.3, 1.0, 3.0)}
MOTION = {"blind": False, "modes": True}  # the EA-motion GP variants -> SlamConfig.motion_modes
LABELS = {"blind": "EA GP without modes (default)", "modes": "EA GP with the leaders' modes"}
COLORS = {"blind": "tab:blue", "modes": "tab:red"}
METRIC = "secure_throughput"


def base_config(size: str) -> slam.SlamConfig:
    """DT-RPPO with the bonus on the reward's scale, at the convergence experiment's sizes (quick:
    one CI-sized round; medium: 5 rounds x 100 slots, 30k twin steps per round)."""
    cfg = convergence.base_config(size=claims_lib.check_size(size))
    return dataclasses.replace(cfg, method="dt-rppo", bonus_scale="reward")


def key(kappa: float) -> str:
    """A kappa's name in the JSON: "kappa=0", "kappa=0.3"."""
    return f"kappa={kappa:g}"


def _twin_summary(histories: list[dict], kappa: float) -> dict:
    """What the twin's training saw per round, mean over seeds: c (twin_mismatch), the bonus
    and, for kappa > 0, the scale it was applied with (mean bonus / (kappa * mean c): the scale
    is one number per run and round, so this recovers it exactly from the history)."""
    c = np.asarray([h["twin_mismatch"] for h in histories], float)  # [S, R]
    b = np.asarray([h["twin_bonus"] for h in histories], float)
    out = {
        "mismatch_per_round": c.mean(0).tolist(),
        "bonus_per_round": b.mean(0).tolist(),
        "real_reward_per_round": np.mean([h["reward"] for h in histories], 0).tolist(),
        # what the bonus is for: a better twin (channel map error against the real channels, in
        # dB) from a fuller fusion buffer; per seed at the last round, for paired comparisons
        "channel_error_db_per_round": np.mean(
            [h["channel_error_db"] for h in histories], 0
        ).tolist(),
        "samples_per_round": np.mean([h["samples"] for h in histories], 0).tolist(),
        "final_channel_error_db_per_seed": [float(h["channel_error_db"][-1]) for h in histories],
    }
    if kappa > 0:
        scale = b / np.maximum(kappa * c, 1e-30)
        out["bonus_scale_per_round"] = scale.mean(0).tolist()
    return out


def train_and_evaluate(base: slam.SlamConfig, seeds: int, size: str, cache) -> dict:
    """Both GP variants, every kappa and seed (one batch per variant, checkpointed), evaluated
    held-out. -> {variant: {kappa key: {"eval": {mode: [S]}, "histories": [S], "seeds": [S]}}}
    and "wall_s"."""
    seed_list = list(range(base.seed, base.seed + seeds))
    kappas = KAPPAS[size]
    out: dict = {"variants": {}, "wall_s": {}}
    for variant, modes in MOTION.items():
        cfg = dataclasses.replace(base, motion_modes=modes)
        res = common.slam_batch(
            cfg,
            seeds,
            ["dt-rppo"],
            scenarios=claims_lib.worlds(seed_list),
            cache_dir=cache,
            kappas=kappas,
        )
        t0 = time.perf_counter()
        ev = claims_lib.evaluate(
            cfg, cfg.twin_learner(), cfg.observation, res.policy["actor"], res.seeds, size
        )
        vals = claims_lib.values(ev, METRIC)
        per_kappa = {}
        for k in kappas:
            idx = [i for i in range(len(res)) if res.kappas[i] == k]
            assert [res.seeds[i] for i in idx] == seed_list  # kappa-major, then seed: paired
            per_kappa[key(k)] = {
                "kappa": k,
                "seeds": seed_list,
                "eval": {mode: [vals[mode][i] for i in idx] for mode in evaluation.MODES},
                "histories": [res[i].history for i in idx],
            }
        out["variants"][variant] = per_kappa
        out["wall_s"][f"dt-slam {variant}"] = float(sum(np.sum(v) for v in res.timings.values()))
        out["wall_s"][f"eval {variant}"] = time.perf_counter() - t0
    return out


def claims(variants: dict, kappas) -> list[dict]:
    """Each kappa > 0 against kappa = 0 (DT-PPO) under each GP variant, greedy and sampled."""
    out = []
    base = key(kappas[0])
    for variant, per in variants.items():
        for k in kappas[1:]:
            for mode in evaluation.MODES:
                out.append(
                    claims_lib.claim(
                        per[key(k)]["eval"][mode],
                        per[base]["eval"][mode],
                        text=f"DT-RPPO {key(k)} above DT-PPO ({variant} EA GP, {mode})",
                        paper="+8.6% (DT-RPPO over DT-PPO)",
                        a=f"dt-rppo {key(k)}",
                        b="dt-ppo (kappa=0)",
                        metric=f"{METRIC} ({mode}, held-out)",
                        direction=+1,
                        paper_fraction=0.086,
                    )
                )
    return out


def mode_differences(variants: dict, kappas) -> list[dict]:
    """Mode-aware minus mode-blind EA GP at each kappa (the paper makes no claim: the verdict
    says whether the paired CI shows the mode inputs helping or hurting)."""
    out = []
    for k in kappas:
        for mode in evaluation.MODES:
            out.append(
                claims_lib.claim(
                    variants["modes"][key(k)]["eval"][mode],
                    variants["blind"][key(k)]["eval"][mode],
                    text=f"the mode-aware EA GP above the mode-blind one ({key(k)}, {mode})",
                    paper="none (the paper's EA model has the trajectory points only)",
                    a=f"modes {key(k)}",
                    b=f"blind {key(k)}",
                    metric=f"{METRIC} ({mode}, held-out)",
                    direction=+1,
                )
            )
    return out


def figure(result: dict, path: pathlib.Path, seeds: int) -> pathlib.Path:
    """Held-out secure throughput vs kappa, mean and 95% CI over seeds, one panel per action
    mode, one line per EA GP variant (kappa on a symlog axis: 0 is DT-PPO)."""
    kappas = result["kappas"]
    positive = [k for k in kappas if k > 0]
    linthresh = min(positive) if positive else 1.0
    fig, axes = plots.figure(len(evaluation.MODES), figsize=(11, 4))
    for ax, mode in zip(axes, evaluation.MODES):
        for i, (variant, per) in enumerate(result["variants"].items()):
            entries = [per[key(k)]["eval"][mode] for k in kappas]
            # the variants side by side at each kappa, so equal means do not hide a line
            d = 0.04 * (i - 0.5)
            ax.errorbar(
                [k * (1 + d) if k > 0 else d * linthresh for k in kappas],
                [e["mean"] for e in entries],
                yerr=[e["ci95"] for e in entries],
                marker="o",
                capsize=3,
                color=COLORS[variant],
                label=f"{LABELS[variant]} (n={seeds})",
            )
        ax.set_xscale("symlog", linthresh=linthresh)
        ax.set_xticks(kappas)
        ax.set_xticklabels([f"{k:g}" for k in kappas])
        ax.set(
            xlabel="kappa (bonus on the real reward's scale; 0 = DT-PPO)",
            ylabel="held-out secure throughput (Mbit/slot)",
            title=f"DT-RPPO vs kappa ({mode} actions)",
        )
        ax.legend(fontsize=8)
    return plots.save(fig, path, dpi=120)


def run(
    name: str = "kappa",
    out="runs",
    quick: bool = False,
    seeds: int | None = None,
    size: str | None = None,
) -> pathlib.Path:
    """Train (or resume), evaluate, decide; -> the folder with kappa.json and kappa.png."""
    t_start = time.perf_counter()
    size = claims_lib.check_size(size or ("quick" if quick else "full"))
    seeds = seeds or (2 if size == "quick" else claims_lib.MIN_SEEDS)
    base = base_config(size)
    name_tag = claims_lib.tag(name, "default", size)
    folder = runs.new_run_dir(out, name_tag)
    cache = pathlib.Path(out) / ".cache" / name_tag
    kappas = KAPPAS[size]
    trained = train_and_evaluate(base, seeds, size, cache)
    variants = {}
    for variant, per in trained["variants"].items():
        variants[variant] = {
            k: {
                "kappa": e["kappa"],
                "motion_modes": MOTION[variant],
                "eval": claims_lib.eval_entry(e["eval"]),
                "per_seed": {"seeds": e["seeds"], **e["eval"]},
                "training": {
                    "label": "training deployments (not held-out)",
                    "final_secure_throughput": claims_lib.mean_ci_n(
                        [h["secure_throughput"][-1] for h in e["histories"]]
                    ),
                },
                "twin": _twin_summary(e["histories"], e["kappa"]),
            }
            for k, e in per.items()
        }
    episodes, length = claims_lib.EVAL[size]
    config = {
        "size": size,
        "slam": base,
        "twin_learner": base.twin_learner(),
        "kappas": list(kappas),
        "motion_variants": MOTION,
        "bonus": "kappa * r_ref * c / c_ref ([I-22]): r_ref = std of the last deployment's "
        "real rewards, c_ref = the GPs' prior variance",
        "evaluation": {
            "episodes": episodes,
            "episode_length": length or base.scenario_config().episode_length,
            "key": "evaluation.heldout_key(seed)",
            "env": "the real env of the seed's world",
        },
        "worlds": "seed s runs in world_seed = s for every kappa and EA GP variant",
    }
    result = {
        "experiment": name_tag.removesuffix("-quick"),
        "eval_metric": METRIC,
        "bonus_scale": base.bonus_scale,
        "kappas": list(kappas),
        "variants": variants,
        "claims": claims(trained["variants"], kappas),
        "other_differences": mode_differences(trained["variants"], kappas),
        "wall_s_by_part": trained["wall_s"],
    }
    total = time.perf_counter() - t_start
    result["wall_s_this_process"] = total
    walls = sum(trained["wall_s"].values())
    result = provenance.stamp(result, config, seeds, walls + max(0.0, total - walls))
    common.save(folder, "kappa", result)
    figure(result, folder / "kappa.png", seeds)
    claims_lib.print_claims(result)
    return folder


__all__ = ["KAPPAS", "MOTION", "base_config", "claims", "figure", "mode_differences", "run"]
