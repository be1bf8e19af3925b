"""Does the entropy bonus keep the policy random? (issue #21, item 5): the schedule head's
DT-RPPO trained with three entropy coefficients, under mode switching and fixed jamming.

The schedule head (``ScenarioConfig.association = "schedule"``, [I-24]) learns far better sampled
policies than the per-GU head, and its greedy policy (every head at its mode) collapses: it
serves the same GUs every slot while their neighbours' data waits (``association``). PPO's loss
has an entropy bonus (``PPOConfig.ent_coef``; the default learner's 0.003), which rewards keeping
the policy random. If that bonus is what keeps the sampled policy a round-robin in effect, a
learner without it (``ent_coef = 0``) should sharpen its policy and its greedy policy should lose
less to its sampled one; a learner with ten times the bonus (0.03) should lose more. If the
randomness is what PPO's own objective asks for (a memoryless policy whose sampling serves the
GUs in turn), the coefficient should change little.

``entropy`` trains each coefficient as one batched program of 2 schemes x seeds (the coefficient
is a static learner setting; the scheme is data, a variant), on the same seeds, worlds, keys and
initial networks, evaluates every final policy held out (``claims.evaluate``: greedy and
sampled), records the twin policy's entropy at the end of every round (the manipulation check:
did the coefficient change the policy's randomness?) and decides, paired over seeds, against the
default coefficient, per scheme:

- the greedy and the sampled reward per slot;
- the greedy - sampled gap (with no bonus: smaller; with ten times the bonus: larger);
- the policy's final entropy (with no bonus: lower; with ten times: higher);

and mode switching against fixed jamming without the bonus (the paper's ordering).

Each coefficient's batch checkpoints every round under ``OUT/.cache/entropy[-size]``, so a
stopped run resumes.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from jaxdt import evaluation
from jaxdt.experiments import association, plots, schemes
from jaxdt.experiments import claims as claims_lib

NAME = "entropy"
PAIR = association.PAIR
METRICS = association.METRICS
HEAD = "schedule"
# each arm: its entropy coefficient (PPOConfig.ent_coef) on top of the default learner's; the
# default arm's coefficient is the learner's own (checked in `arm_config`)
ARMS = {"none": 0.0, "default": 0.003, "x10": 0.03}
ARM_TEXT = {"none": "no entropy bonus", "default": "the default bonus", "x10": "10x the bonus"}
ARM_COLORS = {"none": "tab:green", "default": "tab:purple", "x10": "tab:red"}
# (arm, its expected direction against the default arm: -1 less bonus, +1 more)
CONTRASTS = (("none", -1), ("x10", +1))


def label(scheme: str, arm: str) -> str:
    """The result's method key: ``"mode_switching@none"``."""
    return f"{scheme}@{arm}"


def arm_config(base, arm: str):
    """The size's DT-RPPO run with the schedule head and arm ``arm``'s entropy coefficient."""
    cfg = association.head_config(base, HEAD)
    if arm == "default":
        # the default arm is the learner as it is: if its coefficient moves, so must ARMS
        if cfg.twin_learner().ent_coef != ARMS["default"]:
            raise RuntimeError(f"the default learner's ent_coef is {cfg.twin_learner().ent_coef}")
        return cfg
    return dataclasses.replace(cfg, ppo={**cfg.ppo, "ent_coef": ARMS[arm]})


def train_and_evaluate(base, seeds: int, size: str, cache_dir) -> dict:
    """MS and FJ x seeds under each arm (``schemes.train_and_evaluate``, one batch per arm).
    -> {"seeds", "eval": {label: {metric: {mode: [S]}}}, "entropy": {label: [S][rounds]},
    "jamming": {label: summary}, "wall_s": {"ARM/part": s}}."""
    out: dict = {"eval": {}, "entropy": {}, "jamming": {}, "wall_s": {}}
    for arm in ARMS:
        res = schemes.train_and_evaluate(
            arm_config(base, arm), seeds, size, cache_dir, schemes=PAIR, metrics=METRICS
        )
        out["seeds"] = res["seeds"]
        for s in PAIR:
            out["eval"][label(s, arm)] = {m: res["eval"][s][m] for m in METRICS}
            out["entropy"][label(s, arm)] = res["entropy"][s]
            out["jamming"][label(s, arm)] = schemes.jamming_summary(res["jamming"][s])
        out["wall_s"].update({f"{arm}/{k}": v for k, v in res["wall_s"].items()})
    return out


def _gap(ev: dict, lab: str) -> np.ndarray:
    """greedy - sampled reward per slot, per seed [S]."""
    r = ev[lab]["reward"]
    return np.asarray(r["greedy"], float) - np.asarray(r["sampled"], float)


def _final(entropy: dict, lab: str) -> np.ndarray:
    """The policy's entropy after the last round, per seed [S]."""
    return np.asarray(entropy[lab], float)[:, -1]


def claims(ev: dict, entropy: dict) -> list[dict]:
    """The decided differences above, paired over seeds. ``direction`` is each hypothesis's
    side: less bonus -> lower entropy, a better greedy policy, a smaller greedy - sampled gap."""
    out = []
    what = "reward per slot"
    why = "(not in the paper: the greedy collapse of the schedule head, issue #21 item 5)"
    for arm, sign in CONTRASTS:
        for s in PAIR:
            short = schemes.SHORT[s]
            a, b = label(s, arm), label(s, "default")
            vs = f"{ARM_TEXT[arm]} against {ARM_TEXT['default']}"
            out.append(
                claims_lib.claim(
                    _final(entropy, a),
                    _final(entropy, b),
                    text=f"{short}: {vs}, the policy's final entropy "
                    + ("higher" if sign > 0 else "lower"),
                    paper=why,
                    a=a,
                    b=b,
                    metric="twin policy entropy after the last round (nats)",
                    direction=sign,
                )
            )
            for mode in evaluation.MODES:
                out.append(
                    claims_lib.claim(
                        ev[a]["reward"][mode],
                        ev[b]["reward"][mode],
                        text=f"{short}: {vs}, the {mode} policy "
                        + ("worse" if sign > 0 else "better"),
                        paper=why,
                        a=a,
                        b=b,
                        metric=f"{what} ({mode}, held-out)",
                        direction=-sign,
                    )
                )
            out.append(
                claims_lib.claim(
                    _gap(ev, a),
                    _gap(ev, b),
                    text=f"{short}: {vs}, the greedy policy loses "
                    + ("more" if sign > 0 else "less")
                    + " to the sampled one",
                    paper=why,
                    a=f"greedy - sampled, {a}",
                    b=f"greedy - sampled, {b}",
                    metric=f"greedy - sampled {what} (held-out)",
                    direction=-sign,
                )
            )
    for mode in evaluation.MODES:
        out.append(
            claims_lib.claim(
                ev[label("mode_switching", "none")]["reward"][mode],
                ev[label("fixed_jamming", "none")]["reward"][mode],
                text=f"{ARM_TEXT['none']}: mode switching above fixed jamming ({mode})",
                paper="mode switching best",
                a=label("mode_switching", "none"),
                b=label("fixed_jamming", "none"),
                metric=f"{what} ({mode}, held-out)",
                direction=+1,
            )
        )
    return out


def figure(ev: dict, entropy: dict, seeds: int, path: pathlib.Path) -> pathlib.Path:
    """Left: held-out reward per scheme and arm, greedy and sampled bars. Right: the twin
    policy's entropy after each round, mean ± 95% CI per scheme and arm."""
    fig, (ax, ax_h) = plots.figure(2, figsize=(13, 4.5))
    width = 0.8 / (len(ARMS) * len(evaluation.MODES))
    association.mode_bars(
        ax, ev, "reward", ARMS, width, ARM_COLORS, lambda arm: f"ent_coef {ARMS[arm]:g}"
    )
    ax.axhline(0.0, color="k", linewidth=0.5)
    ax.set(xlabel="jamming scheme", ylabel="held-out reward per slot")
    ax.set_title(f"schedule head, mean ± 95% CI (n={seeds})", fontsize=9)
    ax.legend(fontsize=7, ncol=3)
    for arm in ARMS:
        for s, style in zip(PAIR, ("-", "--"), strict=True):
            h = np.asarray(entropy[label(s, arm)], float)  # [S, rounds]
            cis = [claims_lib.ci(h[:, r]) for r in range(h.shape[1])]
            rounds = np.arange(1, h.shape[1] + 1)
            mean = np.asarray([c["mean"] for c in cis])
            half = np.asarray([c["ci95"] or 0.0 for c in cis])
            text = f"{schemes.SHORT[s]}, ent_coef {ARMS[arm]:g}"
            plots.band(ax_h, rounds, mean, half, text, color=ARM_COLORS[arm])
            ax_h.lines[-1].set(linestyle=style, marker="o", markersize=3)  # one round: a dot
    ax_h.set(xlabel="DT-SLAM round", ylabel="twin policy entropy after the round (nats)")
    ax_h.set_title("training (the twin's last PPO update of each round)", fontsize=9)
    ax_h.legend(fontsize=7)
    return plots.save(fig, path, dpi=120)


def run(
    name: str = NAME,
    out="runs",
    quick: bool = False,
    seeds: int | None = None,
    size: str | None = None,
) -> pathlib.Path:
    """Train (or resume) every arm, evaluate, decide; write NAME.json and NAME.png."""
    run_ = claims_lib.start(name, out, quick, seeds, size, claims_lib.MIN_SEEDS // 2)
    base = schemes.base_config(size=run_.size)
    trained = train_and_evaluate(base, run_.seeds, run_.size, run_.cache)
    ev, entropy = trained["eval"], trained["entropy"]
    result: dict = {"experiment": run_.tag, "eval_metric": "reward", "arms": dict(ARMS)}
    result["methods"] = {
        lab: {
            "eval": claims_lib.eval_entry(ev[lab]["reward"]),
            "per_seed": {"seeds": trained["seeds"], **ev[lab]["reward"]},
            **{m: claims_lib.eval_entry(ev[lab][m]) for m in METRICS if m != "reward"},
            "entropy": {
                "final": claims_lib.ci(_final(entropy, lab)),
                "per_round": entropy[lab],
            },
            "jamming_per_uav": trained["jamming"][lab],
        }
        for lab in ev
    }
    result["claims"] = claims(ev, entropy)
    figure(ev, entropy, run_.seeds, run_.folder / f"{name}.png")
    config = {
        "size": run_.size,
        "slam": base,
        "arms": {arm: arm_config(base, arm).twin_learner().ent_coef for arm in ARMS},
        "head": association.head_config(base, HEAD).scenario,
        "twin_learner": arm_config(base, "default").twin_learner(),
        "evaluation": claims_lib.eval_config(run_.size, base),
        "worlds": "seed s runs in world_seed = s for every scheme and arm",
    }
    return claims_lib.finish(run_, result, config, dict(trained["wall_s"]))


__all__ = [
    "ARMS",
    "ARM_TEXT",
    "CONTRASTS",
    "HEAD",
    "METRICS",
    "NAME",
    "PAIR",
    "arm_config",
    "claims",
    "label",
    "run",
]
