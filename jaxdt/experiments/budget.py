"""Mode switching vs fixed jamming as the twin-training budget grows (issue #21, item 5).

Mode switching's action space contains every fixed-jamming policy, so a learner that finds good
policies cannot end clearly below fixed jamming; at the medium size it does (``schemes``: MS - FJ
< 0, paired over 16 seeds), and its greedy policies learn a dedicated jammer, i.e. a learned
fixed jamming. One explanation left is the budget: fixed jamming is told who jams, mode
switching must find it. If so, the gap closes as the budget grows.

``schemes-budget`` trains DT-RPPO under mode switching and fixed jamming (the scheme is data: a
variant each, one batched program per budget) on the same seeds, worlds, keys and initial
policies at each multiple ``m`` of the size's twin steps per round (``twin_timesteps * m``; the
real interactions, rounds and slots stay the same), evaluates every final policy held out
(``claims.evaluate``: greedy and sampled) and reports, per budget, the paired MS - FJ reward
per slot, and across budgets the paired change of that gap (seed s's gap at the largest budget
minus its gap at the smallest). Each budget's batch checkpoints every round under
``OUT/.cache/schemes-budget[-size]``, so a stopped run resumes.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from jaxdt import evaluation
from jaxdt.experiments import claims as claims_lib
from jaxdt.experiments import plots, schemes

NAME = "schemes-budget"
PAIR = ("mode_switching", "fixed_jamming")
METRICS = ("reward", "secure_throughput", "eavesdropped")
# multiples of the size's twin steps per round; the first is the size's own (schemes' run)
BUDGETS = {"quick": (1, 2), "medium": (1, 3), "full": (1, 3)}


def budget_config(base, multiple: int):
    """The size's DT-RPPO run with ``multiple`` x its twin steps per round (nothing else)."""
    return dataclasses.replace(base, twin_timesteps=int(base.twin_timesteps * multiple))


def train_and_evaluate(cfg, seeds: int, size: str, cache_dir) -> dict:
    """MS and FJ x seeds at one budget: ``schemes.train_and_evaluate`` for the pair, one batch.
    -> {"eval": {scheme: {metric: {mode: [S]}}}, "jamming": {scheme: jamming_summary},
    "wall_s": {"dt-slam", "eval"}, "twin_env_steps_per_run"}."""
    res = schemes.train_and_evaluate(cfg, seeds, size, cache_dir, schemes=PAIR)
    return {
        "eval": {s: {m: res["eval"][s][m] for m in METRICS} for s in PAIR},
        "jamming": {s: schemes.jamming_summary(res["jamming"][s]) for s in PAIR},
        "wall_s": res["wall_s"],
        "twin_env_steps_per_run": int(cfg.rounds * cfg.twin_timesteps),
    }


def gap_claims(ev: dict, multiple: int) -> list[dict]:
    """Mode switching above fixed jamming at one budget, greedy and sampled (paired)."""
    return [
        claims_lib.claim(
            ev["mode_switching"]["reward"][mode],
            ev["fixed_jamming"]["reward"][mode],
            text=f"mode switching above fixed jamming at {multiple}x the twin budget ({mode})",
            paper="mode switching best",
            a="mode_switching",
            b="fixed_jamming",
            metric=f"reward per slot ({mode}, held-out)",
            direction=+1,
        )
        for mode in evaluation.MODES
    ]


def _gap(ev: dict, mode: str) -> np.ndarray:
    return np.asarray(ev["mode_switching"]["reward"][mode]) - np.asarray(
        ev["fixed_jamming"]["reward"][mode]
    )


def closing_claims(by_budget: dict, lo: int, hi: int) -> list[dict]:
    """The gap MS - FJ closes with the budget: seed s's gap at ``hi`` x minus its gap at ``lo`` x,
    paired over seeds (direction +1: the gap grows toward mode switching)."""
    return [
        claims_lib.claim(
            _gap(by_budget[hi]["eval"], mode),
            _gap(by_budget[lo]["eval"], mode),
            text=f"the MS - FJ gap grows with the twin budget, {lo}x -> {hi}x ({mode})",
            paper="(not in the paper: the explanation tested for MS below FJ)",
            a=f"gap at {hi}x",
            b=f"gap at {lo}x",
            metric=f"MS - FJ reward per slot ({mode}, held-out)",
            direction=+1,
        )
        for mode in evaluation.MODES
    ]


def run(
    name: str = NAME,
    out="runs",
    quick: bool = False,
    seeds: int | None = None,
    size: str | None = None,
) -> pathlib.Path:
    """Train (or resume) every budget, evaluate, decide; write NAME.json and NAME.png."""
    run_ = claims_lib.start(name, out, quick, seeds, size, claims_lib.MIN_SEEDS // 2)
    size, seeds, folder, cache = run_.size, run_.seeds, run_.folder, run_.cache
    base = schemes.base_config(size=size)
    budgets = BUDGETS[size]
    by_budget = {m: train_and_evaluate(budget_config(base, m), seeds, size, cache) for m in budgets}
    result: dict = {"experiment": run_.tag, "eval_metric": "reward"}
    result["budgets"] = {
        str(m): {
            "twin_timesteps_per_round": budget_config(base, m).twin_timesteps,
            "twin_env_steps_per_run": r["twin_env_steps_per_run"],
            "methods": {
                s: {
                    "eval": claims_lib.eval_entry(r["eval"][s]["reward"]),
                    "per_seed": r["eval"][s],
                    **{
                        m2: claims_lib.eval_entry(r["eval"][s][m2])
                        for m2 in METRICS
                        if m2 != "reward"
                    },
                    "jamming_per_uav": r["jamming"][s],
                }
                for s in PAIR
            },
            "claims": gap_claims(r["eval"], m),
        }
        for m, r in by_budget.items()
    }
    result["claims"] = [c for m in budgets for c in result["budgets"][str(m)]["claims"]]
    result["claims"] += closing_claims(by_budget, budgets[0], budgets[-1])
    fig, axes = plots.figure(2, figsize=(11, 4))
    x = np.asarray(budgets, float)
    for ax, mode in zip(axes, evaluation.MODES):
        for s in PAIR:
            cis = [claims_lib.ci(by_budget[m]["eval"][s]["reward"][mode]) for m in budgets]
            mean = np.asarray([c["mean"] for c in cis], float)
            half = np.asarray([c["ci95"] or 0.0 for c in cis], float)
            ax.errorbar(x, mean, half, marker="o", capsize=4, color=plots.COLORS[s], label=s)
        ax.set(
            xlabel="twin steps per round (multiple of the size's)",
            ylabel="held-out reward per slot",
            title=f"{mode} actions, mean ± 95% CI (n={seeds})",
            xticks=x,
        )
        ax.legend()
    plots.save(fig, folder / f"{name}.png", dpi=120)
    walls = {f"{m}x/{k}": v for m, r in by_budget.items() for k, v in r["wall_s"].items()}
    config = {
        "size": size,
        "slam": base,
        "budgets": list(budgets),
        "twin_learner": base.twin_learner(),
        "evaluation": claims_lib.eval_config(size, base),
        "worlds": "seed s runs in world_seed = s for every scheme and budget",
    }
    return claims_lib.finish(run_, result, config, walls)
