"""Jamming power (paper Fig. "throughput under different schemes" (b)): BS and EA-UAV throughput
of fixed jamming and mode switching against the jamming power p_j, with no jamming as the
reference, and the paper's claims about it, decided.

The policies are the schemes experiment's: DT-RPPO at the same size (``schemes.base_config``),
one per scheme, power and seed, all in ONE batched program (scheme and power are data: a variant
each; no jamming runs once per seed, since p_j does not enter it). Seed s is world
``world_seed = s``, keys and initial policy for every (scheme, power), so every difference at a
seed is paired. Every number is the held-out evaluation (``claims.evaluate``): E episodes from
``heldout_key(seed)`` in the real env of the seed's world under the run's scheme and power,
greedy and sampled, with the UAVs in jamming mode per slot (the env's ``jamming`` info).

The paper's claims, each a paired difference over seeds (greedy and sampled):

- fixed jamming: the EA-UAV's throughput falls as p_j rises (highest vs lowest power), and the
  BS throughput first rises (middle vs lowest) then saturates (highest vs middle: a CI that
  includes 0 agrees, reported with the other differences);
- mode switching: the UAVs jam more at middle power than at low power, and less again at high
  power ("even brief jamming is sufficient");
- no jamming: the EA-UAV intercepts the most (no jamming vs fixed jamming at the lowest power).
"""

from __future__ import annotations

import pathlib
import time

import numpy as np

from jaxdt import evaluation
from jaxdt.experiments import claims as claims_lib
from jaxdt.experiments import common, plots, schemes

NAME = "jamming-power"
JAMMING = ("fixed_jamming", "mode_switching")  # the schemes that p_j enters
# the paper's figure spans 18-30 dBm; quick and medium keep its ends and middle (every claim)
POWERS = {
    "quick": (18.0, 24.0, 30.0),
    "medium": (18.0, 24.0, 30.0),
    "full": (18.0, 21.0, 24.0, 27.0, 30.0),
}
METRICS = ("throughput", "eavesdropped", "secure_throughput", "reward", "jamming")


def label(scheme: str, power: float | None = None) -> str:
    """A run's name in the result: ``fixed_jamming@24dBm``; no jamming has no power."""
    return scheme if power is None else f"{scheme}@{power:g}dBm"


def variants(powers) -> list[dict]:
    """Every jamming scheme at every power, then no jamming once (scheme-major, then power)."""
    out = [{"jam_scheme": s, "jamming_power_dbm": float(p)} for s in JAMMING for p in powers]
    return out + [{"jam_scheme": "no_jamming"}]


def _label_of(variant: dict) -> str:
    return label(variant["jam_scheme"], variant.get("jamming_power_dbm"))


def train_and_evaluate(base, seeds: int, size: str, cache_dir=None) -> dict:
    """DT-RPPO under every variant x seed (one batched program, checkpointed every round under
    ``cache_dir``), then the held-out evaluation of every final policy (one vmapped program).
    -> {"seeds": [S], "eval": {label: {metric: {mode: [S]}}}, "wall_s": {...}}."""
    seed_list = list(range(base.seed, base.seed + seeds))
    powers = POWERS[size]
    res = common.slam_batch(
        base,
        seeds,
        ["dt-rppo"],
        scenarios=claims_lib.worlds(seed_list),
        variants=variants(powers),
        cache_dir=cache_dir,
    )
    t0 = time.perf_counter()
    ev = claims_lib.evaluate(
        base,
        base.twin_learner(),
        base.observation,
        res.policy["actor"],
        res.seeds,
        size,
        variants=res.variants,
        metrics=METRICS,
    )
    per_run = {m: claims_lib.values(ev, m) for m in METRICS}
    out: dict = {"seeds": seed_list, "eval": {}}
    for v in variants(powers):
        idx = [i for i in range(len(res)) if res.variants[i] == v]
        assert [res.seeds[i] for i in idx] == seed_list  # variant-major, then seed: paired
        out["eval"][_label_of(v)] = {
            m: {mode: [per_run[m][mode][i] for i in idx] for mode in evaluation.MODES}
            for m in METRICS
        }
    out["wall_s"] = {
        "dt-slam": float(sum(np.sum(v) for v in res.timings.values())),
        "eval": time.perf_counter() - t0,
    }
    return out


def _claim(ev, a, b, metric, mode, text, paper, direction, what):
    return claims_lib.claim(
        ev[a][metric][mode],
        ev[b][metric][mode],
        text=f"{text} ({mode})",
        paper=paper,
        a=a,
        b=b,
        metric=f"{what} ({mode}, held-out)",
        direction=direction,
    )


def claims(ev: dict, powers) -> tuple[list[dict], list[dict]]:
    """The paper's claims (above), and the saturation of fixed jamming's BS throughput (no
    direction: "ci includes 0" agrees). -> (claims, other differences)."""
    low, mid, high = powers[0], powers[len(powers) // 2], powers[-1]
    fj = lambda p: label("fixed_jamming", p)  # noqa: E731
    ms = lambda p: label("mode_switching", p)  # noqa: E731
    ea, bs, jam = "EA-UAV intercepted Mbit/slot", "BS throughput Mbit/slot", "UAVs jamming per slot"
    out, other = [], []
    for mode in evaluation.MODES:
        out.append(_claim(
            ev, fj(high), fj(low), "eavesdropped", mode,
            f"fixed jamming: EA-UAV throughput falls with jamming power, {high:g} vs {low:g} dBm",
            "EA-UAV throughput decreases steadily as jamming power increases", -1, ea,
        ))  # fmt: skip
        if mid not in (low, high):
            out.append(_claim(
                ev, fj(mid), fj(low), "throughput", mode,
                f"fixed jamming: BS throughput first rises, {mid:g} vs {low:g} dBm",
                "BS throughput first increases, then saturates", +1, bs,
            ))  # fmt: skip
            out.append(_claim(
                ev, ms(mid), ms(low), "jamming", mode,
                f"mode switching jams more at {mid:g} than at {low:g} dBm",
                "UAVs switch to jamming more frequently as jamming power increases", +1, jam,
            ))  # fmt: skip
            out.append(_claim(
                ev, ms(high), ms(mid), "jamming", mode,
                f"mode switching jams less at {high:g} than at {mid:g} dBm",
                "at high power even brief jamming deters the eavesdropper", -1, jam,
            ))  # fmt: skip
            d = _claim(
                ev, fj(high), fj(mid), "throughput", mode,
                f"fixed jamming: BS throughput saturates, {high:g} vs {mid:g} dBm",
                "saturates when jamming becomes excessive", +1, bs,
            )  # fmt: skip
            lo = d["diff_mean"] - (d["diff_ci95"] or 0.0)
            hi = d["diff_mean"] + (d["diff_ci95"] or 0.0)
            d["verdict"] = "ci includes 0" if lo <= 0.0 <= hi else "ci excludes 0"
            other.append(d)
        out.append(_claim(
            ev, "no_jamming", fj(low), "eavesdropped", mode,
            f"the EA-UAV intercepts most without jamming, vs fixed jamming at {low:g} dBm",
            "in the no-jamming case the EA-UAV achieves its maximum throughput", +1, ea,
        ))  # fmt: skip
    return out, other


def figure(ev: dict, powers, seeds: int, path: pathlib.Path) -> pathlib.Path:
    """BS throughput, EA-UAV throughput and UAVs jamming per slot vs p_j; greedy solid, sampled
    dashed; no jamming a horizontal band."""
    panels = (
        ("throughput", "BS throughput (Mbit/slot)"),
        ("eavesdropped", "EA-UAV intercepted (Mbit/slot)"),
        ("jamming", "UAVs in jamming mode per slot"),
    )
    fig, axes = plots.figure(len(panels), figsize=(16, 4.5))
    x = np.asarray(powers, float)
    for ax, (metric, ylabel) in zip(axes, panels):
        for mode, style in (("greedy", "-"), ("sampled", "--")):
            for s in JAMMING:
                cis = [claims_lib.ci(ev[label(s, p)][metric][mode]) for p in powers]
                ax.errorbar(
                    x, [c["mean"] for c in cis], yerr=[c["ci95"] or 0.0 for c in cis],
                    marker="o", capsize=3, linestyle=style, color=plots.COLORS[s],
                    label=f"{schemes.SHORT[s]} {mode}",
                )  # fmt: skip
            c = claims_lib.ci(ev["no_jamming"][metric][mode])
            ax.axhline(c["mean"], color=plots.COLORS["no_jamming"], linestyle=style,
                       label=f"NJ {mode}")  # fmt: skip
        ax.set(xlabel="jamming power (dBm)", ylabel=f"held-out {ylabel}")
        ax.set_title(f"{ylabel}, mean ± 95% CI (n={seeds})", fontsize=9)
        ax.legend(fontsize=7)
    return plots.save(fig, path, dpi=120)


def run(
    name: str = NAME,
    out="runs",
    quick: bool = False,
    seeds: int | None = None,
    size: str | None = None,
) -> pathlib.Path:
    """Train (or resume), evaluate, decide; write NAME.json and NAME.png. -> the folder."""
    run_ = claims_lib.start(name, out, quick, seeds, size, claims_lib.MIN_SEEDS // 2)
    base = schemes.base_config(size=run_.size)
    powers = POWERS[run_.size]
    trained = train_and_evaluate(base, run_.seeds, run_.size, run_.cache)
    ev = trained["eval"]
    result: dict = {
        "experiment": run_.tag,
        "eval_metric": "throughput",
        "powers_dbm": list(powers),
    }
    result["methods"] = {
        lab: {
            "eval": claims_lib.eval_entry(ev[lab]["throughput"]),
            "per_seed": {"seeds": trained["seeds"], **ev[lab]["throughput"]},
            **{m: claims_lib.eval_entry(ev[lab][m]) for m in METRICS if m != "throughput"},
        }
        for lab in ev
    }
    result["claims"], result["other_differences"] = claims(ev, powers)
    figure(ev, powers, run_.seeds, run_.folder / f"{name}.png")
    config = {
        "size": run_.size,
        "slam": base,
        "twin_learner": base.twin_learner(),
        "variants": variants(powers),
        "evaluation": claims_lib.eval_config(
            run_.size,
            base,
            env="the real env of the seed's world under the run's scheme and jamming power",
            metrics=list(METRICS),
        ),
        "worlds": "seed s runs in world_seed = s for every scheme and power",
    }
    return claims_lib.finish(run_, result, config, dict(trained["wall_s"]))


__all__ = ["JAMMING", "METRICS", "NAME", "POWERS", "claims", "label", "run", "variants"]
