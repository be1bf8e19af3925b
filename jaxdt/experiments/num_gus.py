"""Secure throughput vs the number of GUs (paper Fig. "throughput under different schemes" (a)):
Ideal PPO, DT-PPO and DT-RPPO at each GU count, and the paper's claims about it, decided.

Each GU count is the convergence experiment at that scenario (``convergence.train_methods``:
DT-PPO and DT-RPPO in one batched program, Ideal PPO at equal real interactions and at equal
learner compute, every final policy evaluated held out). The number of GUs fixes array shapes,
so each count is its own batch, checkpointed and cached under ``OUT/.cache``: a stopped run
resumes from its finished counts and from the round in flight. Seed s is world
``world_seed = s`` at every count (the GU draws are prefix-consistent: the first 10 GUs of a
30-GU world are the 10-GU world), keys and initial policy for every method, so differences
between methods at a count, and between counts of one method, are paired.

The paper's claims, each a paired difference over seeds (greedy and sampled):

- secure throughput rises with the number of GUs (DT-RPPO, most vs fewest GUs);
- DT-RPPO above DT-PPO with few GUs and with many (DT-PPO's gap at both ends);
- Ideal PPO (equal compute) is the upper bound, with few GUs and with many.
"""

from __future__ import annotations

import dataclasses
import pathlib

from jaxdt import evaluation, slam
from jaxdt.experiments import claims as claims_lib
from jaxdt.experiments import convergence, plots

NAME = "num-gus"
COUNTS = {"quick": (10, 30), "medium": (10, 30, 50), "full": (10, 20, 30, 40, 50)}
METHODS = convergence.METHODS


def label(method: str, count: int) -> str:
    """A run's name in the result: ``dt-rppo@10GUs``."""
    return f"{method}@{count}GUs"


def at_count(base, count: int):
    """``base`` with ``count`` GUs."""
    return dataclasses.replace(base, scenario={**base.scenario, "num_gus": int(count)})


def _claim(per, a, b, mode, text, paper, direction):
    return claims_lib.claim(
        per[a][mode],
        per[b][mode],
        text=f"{text} ({mode})",
        paper=paper,
        a=a,
        b=b,
        metric=f"secure throughput Mbit/slot ({mode}, held-out)",
        direction=direction,
    )


def claims(per: dict, counts) -> list[dict]:
    """per: {label: {mode: [S]}} of secure throughput. -> the paper's claims (above)."""
    few, many = counts[0], counts[-1]
    out = []
    for mode in evaluation.MODES:
        out.append(_claim(
            per, label("dt-rppo", many), label("dt-rppo", few), mode,
            f"secure throughput rises with the number of GUs, {many} vs {few} (DT-RPPO)",
            "secure throughput increases with the number of GUs", +1,
        ))  # fmt: skip
        for n in (few, many):
            out.append(_claim(
                per, label("dt-rppo", n), label("dt-ppo", n), mode,
                f"DT-RPPO above DT-PPO with {n} GUs",
                "DT-PPO below Ideal PPO with few GUs and with many; RPPO close to it", +1,
            ))  # fmt: skip
            out.append(_claim(
                per, label("ideal-ppo-equal-compute", n), label("dt-rppo", n), mode,
                f"Ideal PPO (equal compute) is the upper bound with {n} GUs",
                "Ideal PPO is the upper bound", +1,
            ))  # fmt: skip
    return out


def figure(per: dict, counts, seeds: int, path: pathlib.Path) -> pathlib.Path:
    """Held-out secure throughput vs number of GUs, one line per method; greedy solid, sampled
    dashed (two panels)."""
    fig, axes = plots.figure(2, figsize=(12, 4.5))
    colors = convergence.COLORS
    for ax, mode in zip(axes, evaluation.MODES):
        for m in METHODS:
            cis = [claims_lib.ci(per[label(m, n)][mode]) for n in counts]
            ax.errorbar(
                counts, [c["mean"] for c in cis], yerr=[c["ci95"] or 0.0 for c in cis],
                marker="o", capsize=3, color=colors.get(m), label=m,
            )  # fmt: skip
        ax.set(xlabel="number of GUs", ylabel=f"held-out secure throughput, {mode} (Mbit/slot)")
        ax.set_title(f"{mode} policy, mean ± 95% CI (n={seeds})", fontsize=9)
        ax.legend(fontsize=8)
    return plots.save(fig, path, dpi=120)


def run(
    name: str = NAME,
    out="runs",
    quick: bool = False,
    seeds: int | None = None,
    size: str | None = None,
) -> pathlib.Path:
    """Train (or resume) every count, evaluate, decide; write NAME.json and NAME.png."""
    run_ = claims_lib.start(name, out, quick, seeds, size, claims_lib.MIN_SEEDS // 2)
    base = convergence.base_config(size=run_.size)
    counts = COUNTS[run_.size]
    methods, per, walls = {}, {}, {}
    for n in counts:
        got, _, wall = convergence.train_methods(
            at_count(base, n), run_.seeds, run_.size, run_.cache
        )
        for m in METHODS:
            methods[label(m, n)] = {k: got[m][k] for k in ("eval", "per_seed", "env_steps")}
            per[label(m, n)] = {mode: got[m]["per_seed"][mode] for mode in evaluation.MODES}
        walls |= {f"{part}@{n}GUs": s for part, s in wall.items()}
    result: dict = {
        "experiment": run_.tag,
        "eval_metric": "secure_throughput",
        "counts": list(counts),
        "methods": methods,
        "claims": claims(per, counts),
    }
    figure(per, counts, run_.seeds, run_.folder / f"{name}.png")
    config = {
        "size": run_.size,
        "slam": base,
        "twin_learner": base.twin_learner(),
        "counts": list(counts),
        "ideal_learner": {
            b: convergence.ideal_config(base, b).ideal_learner() for b in slam.IDEAL_BUDGETS
        },
        "evaluation": claims_lib.eval_config(
            run_.size, base, env="the real env of the seed's world with the count's GUs"
        ),
        "worlds": "seed s runs in world_seed = s for every method and count",
    }
    return claims_lib.finish(run_, result, config, walls)


__all__ = ["COUNTS", "METHODS", "NAME", "at_count", "claims", "label", "run"]
