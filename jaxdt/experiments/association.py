"""A policy that schedules (issue #21, item 5): the per-UAV association head against the per-GU
one, under the jamming schemes.

Today's association head is one categorical per GU (idle or a UAV). Independent per-GU choices
cannot express a coordinated schedule, and the greedy policy (every head at its mode) of a
jamming scheme collapses: with the association alone at its mode the reward falls to about 0
(``heads``). ``ScenarioConfig.association = "schedule"`` gives each UAV one categorical over the
GUs (idle or GU q), the literal reading of (3), Sigma_q x_{q,z} <= 1 [I-24]: a deterministic
schedule is then one of the policy's own modes. A schedule that serves every GU in turn needs
to know whom it served: the policy observes the GUs' channels, not their queues, so its greedy
schedule serves the same GUs every slot. The third head is the schedule head observing each
GU's slots since it was last served (``observation = "served"``, what the UAVs know) [I-25].

``association`` trains DT-RPPO under mode switching and fixed jamming with each head (the head
fixes the action's shape, so one batched program per head; the scheme is data, a variant), on
the same seeds, worlds, keys and initial networks other than the head, evaluates every final
policy held out (``claims.evaluate``: greedy and sampled) and decides, paired over seeds:

- the schedule head above the per-GU head (reward per slot), per scheme and action mode: the
  issue's "keep it if it learns better policies (greedy and sampled)";
- its greedy policy losing less to its sampled one: (greedy - sampled) under the schedule head
  minus the same under the per-GU head, per scheme;
- the schedule head observing the service age above the schedule head without it, per scheme
  and action mode, and its greedy - sampled gap against the schedule head's;
- mode switching above fixed jamming under each schedule head (the paper's ordering).

Each head's batch checkpoints every round under ``OUT/.cache/association[-size]``, so a
stopped run resumes.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from jaxdt import evaluation
from jaxdt.experiments import claims as claims_lib
from jaxdt.experiments import plots, schemes

NAME = "association"
PAIR = ("mode_switching", "fixed_jamming")
# the protocol's metrics, then what a schedule does to the GUs' data (info keys, per slot)
METRICS = (
    "reward", "secure_throughput", "eavesdropped", "throughput", "collected", "dropped", "queued",
)  # fmt: skip
# each head: its scenario settings (the head fixes the action's and observation's shapes)
HEADS = {
    "per_gu": {"association": "per_gu"},
    "schedule": {"association": "schedule"},
    "served": {"association": "schedule", "observation": "served"},
}
HEAD_TEXT = {"per_gu": "per-GU head", "schedule": "schedule head", "served": "schedule + age"}
HEAD_COLORS = {"per_gu": "tab:blue", "schedule": "tab:purple", "served": "tab:green"}


def label(scheme: str, head: str) -> str:
    """The result's method key: ``"mode_switching@schedule"``."""
    return f"{scheme}@{head}"


def head_config(base, head: str):
    """The size's DT-RPPO run with head ``head`` (``HEADS``; nothing else)."""
    return dataclasses.replace(base, scenario={**base.scenario, **HEADS[head]})


def train_and_evaluate(base, seeds: int, size: str, cache_dir) -> dict:
    """MS and FJ x seeds under each head (``schemes.train_and_evaluate``, one batch per head).
    -> {"seeds", "eval": {label: {metric: {mode: [S]}}}, "jamming": {label: summary},
    "wall_s": {"HEAD/part": s}}."""
    out: dict = {"eval": {}, "jamming": {}, "wall_s": {}}
    for head in HEADS:
        res = schemes.train_and_evaluate(
            head_config(base, head), seeds, size, cache_dir, schemes=PAIR, metrics=METRICS
        )
        out["seeds"] = res["seeds"]
        for s in PAIR:
            out["eval"][label(s, head)] = {m: res["eval"][s][m] for m in METRICS}
            out["jamming"][label(s, head)] = schemes.jamming_summary(res["jamming"][s])
        out["wall_s"].update({f"{head}/{k}": v for k, v in res["wall_s"].items()})
    return out


def _gap(ev: dict, lab: str) -> np.ndarray:
    """greedy - sampled reward per slot, per seed [S]."""
    r = ev[lab]["reward"]
    return np.asarray(r["greedy"], float) - np.asarray(r["sampled"], float)


# (head a, head b, what a adds, where the question comes from): each pair's claims
HEAD_PAIRS = (
    ("schedule", "per_gu", "the schedule head", "a head that can schedule, issue #21 item 5"),
    ("served", "schedule", "the service age", "an observation to schedule by [I-25]"),
)


def claims(ev: dict) -> list[dict]:
    """The decided differences above, paired over seeds."""
    out = []
    what = "reward per slot"
    for a, b, adds, why in HEAD_PAIRS:
        for s in PAIR:
            short = schemes.SHORT[s]
            for mode in evaluation.MODES:
                out.append(
                    claims_lib.claim(
                        ev[label(s, a)]["reward"][mode],
                        ev[label(s, b)]["reward"][mode],
                        text=f"{short}: {HEAD_TEXT[a]} above {HEAD_TEXT[b]} ({mode})",
                        paper=f"(not in the paper: {why})",
                        a=label(s, a),
                        b=label(s, b),
                        metric=f"{what} ({mode}, held-out)",
                        direction=+1,
                    )
                )
            out.append(
                claims_lib.claim(
                    _gap(ev, label(s, a)),
                    _gap(ev, label(s, b)),
                    text=f"{short}: with {adds}, the greedy policy loses less to the sampled one",
                    paper="(not in the paper: the greedy collapse of the per-GU head)",
                    a=f"greedy - sampled, {label(s, a)}",
                    b=f"greedy - sampled, {label(s, b)}",
                    metric=f"greedy - sampled {what} (held-out)",
                    direction=+1,
                )
            )
    for head in (h for h in HEADS if HEADS[h]["association"] == "schedule"):
        for mode in evaluation.MODES:
            out.append(
                claims_lib.claim(
                    ev[label("mode_switching", head)]["reward"][mode],
                    ev[label("fixed_jamming", head)]["reward"][mode],
                    text=f"{HEAD_TEXT[head]}: mode switching above fixed jamming ({mode})",
                    paper="mode switching best",
                    a=label("mode_switching", head),
                    b=label("fixed_jamming", head),
                    metric=f"{what} ({mode}, held-out)",
                    direction=+1,
                )
            )
    return out


def mode_bars(ax, ev: dict, metric: str, arms, width: float, colors: dict, text) -> None:
    """Greedy (solid) and sampled (light) bars of ``metric`` per scheme of ``PAIR`` for each arm
    (a head here, an entropy coefficient in ``entropy``), mean ± 95% CI; ``ev`` keyed by
    ``label(scheme, arm)``, ``text(arm)`` the legend's name of an arm."""
    x = np.arange(len(PAIR), dtype=float)
    bars = [(arm, m) for arm in arms for m in evaluation.MODES]
    for i, (arm, mode) in enumerate(bars):
        cis = [claims_lib.ci(ev[label(s, arm)][metric][mode]) for s in PAIR]
        ax.bar(
            x + (i - (len(bars) - 1) / 2) * width,
            [c["mean"] for c in cis],
            width,
            yerr=[c["ci95"] or 0.0 for c in cis],
            capsize=3,
            color=colors[arm],
            alpha=1.0 if mode == "greedy" else 0.5,
            label=f"{text(arm)}, {mode}",
        )
    ax.set_xticks(x, [schemes.SHORT[s] for s in PAIR])


def figure(ev: dict, seeds: int, path: pathlib.Path) -> pathlib.Path:
    """Held-out reward, secure throughput and data collected per scheme and head, greedy and
    sampled bars."""
    panels = (
        ("reward", "reward per slot"),
        ("secure_throughput", "secure throughput (Mbit/slot)"),
        ("collected", "collected from the GUs (Mbit/slot)"),
    )
    fig, axes = plots.figure(len(panels), figsize=(16, 4.5))
    width = 0.8 / (2 * len(HEADS))
    for ax, (metric, ylabel) in zip(axes, panels):
        mode_bars(ax, ev, metric, HEADS, width, HEAD_COLORS, lambda h: HEAD_TEXT[h])
        ax.axhline(0.0, color="k", linewidth=0.5)
        ax.set(xlabel="jamming scheme", ylabel=f"held-out {ylabel}")
        ax.set_title(f"{ylabel}, mean ± 95% CI (n={seeds})", fontsize=9)
    # one legend for the three panels, above them: inside a panel it would cover the bars
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=len(labels), fontsize=8, frameon=False)
    return plots.save(fig, path, dpi=120, rect=(0.0, 0.0, 1.0, 0.93))


def run(
    name: str = NAME,
    out="runs",
    quick: bool = False,
    seeds: int | None = None,
    size: str | None = None,
) -> pathlib.Path:
    """Train (or resume) both heads, evaluate, decide; write NAME.json and NAME.png."""
    run_ = claims_lib.start(name, out, quick, seeds, size, claims_lib.MIN_SEEDS // 2)
    base = schemes.base_config(size=run_.size)
    trained = train_and_evaluate(base, run_.seeds, run_.size, run_.cache)
    ev = trained["eval"]
    result: dict = {"experiment": run_.tag, "eval_metric": "reward", "heads": list(HEADS)}
    result["methods"] = {
        lab: {
            "eval": claims_lib.eval_entry(ev[lab]["reward"]),
            "per_seed": {"seeds": trained["seeds"], **ev[lab]["reward"]},
            **{m: claims_lib.eval_entry(ev[lab][m]) for m in METRICS if m != "reward"},
            "jamming_per_uav": trained["jamming"][lab],
        }
        for lab in ev
    }
    result["claims"] = claims(ev)
    figure(ev, run_.seeds, run_.folder / f"{name}.png")
    config = {
        "size": run_.size,
        "slam": base,
        "heads": {h: head_config(base, h).scenario for h in HEADS},
        "twin_learner": base.twin_learner(),
        "evaluation": claims_lib.eval_config(run_.size, base),
        "worlds": "seed s runs in world_seed = s for every scheme and head",
    }
    return claims_lib.finish(run_, result, config, dict(trained["wall_s"]))


__all__ = [
    "HEADS",
    "HEAD_PAIRS",
    "HEAD_TEXT",
    "METRICS",
    "NAME",
    "PAIR",
    "claims",
    "head_config",
    "label",
    "mode_bars",
    "run",
]
