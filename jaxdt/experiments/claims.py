"""What every experiment that decides a claim of the paper shares: the sizes, the seed worlds,
the held-out evaluation of a batch of runs and the paired claim with the seeds it would need.

Seed s is the same world (``world_seed = s``: GU layout, shadowing, traffic), keys and initial
policy for every method or scheme compared at it, so a difference at a seed is paired; each
claim is ``stats.paired`` over the seeds, with the seeds its effect would need at the observed
paired standard deviation (never fewer than ``MIN_SEEDS``).
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import time
from collections.abc import Sequence
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

import jaxdt
from jaxdt import evaluation, provenance, slam, stats
from jaxdt.experiments import common
from jaxdt.slam.algorithm import _stack, scenario_configs

SIZES = ("quick", "medium", "full")
# held-out evaluation per size: (episodes, slots per episode; None = the env's T)
EVAL = {"quick": (4, 20), "medium": (64, None), "full": (64, None)}
MIN_SEEDS = 16  # the floor for headline claims: seeds_needed never reports fewer


def check_size(size: str) -> str:
    if size not in SIZES:
        raise ValueError(f"size={size!r}: one of {list(SIZES)}")
    return size


def tag(name: str, preset: str, size: str, association: str = "per_gu") -> str:
    """A run's folder and cache name: NAME[-paper][-max-weight|-schedule][-quick|-medium]."""
    setting = "" if association == "per_gu" else "-" + association.replace("_", "-")
    return (
        name
        + ("-paper" if preset == "paper" else "")
        + setting
        + ("" if size == "full" else f"-{size}")
    )


def with_association(base: slam.SlamConfig, association: str) -> slam.SlamConfig:
    """``base`` with ``ScenarioConfig.association`` set (the default, the paper's per-GU head,
    leaves it as it is, so a default run's config and cache key do not change)."""
    if association == "per_gu":
        return base
    return dataclasses.replace(base, scenario={**base.scenario, "association": association})


@dataclass(frozen=True)
class Run:
    """One decided experiment's run: its name, size and seed count, where it writes
    (``folder``) and caches its finished batches (``cache``), and when it started."""

    name: str
    size: str
    seeds: int
    folder: pathlib.Path
    cache: pathlib.Path
    t_start: float

    @property
    def tag(self) -> str:
        return tag(self.name, "default", self.size)


def start(
    name: str,
    out,
    quick: bool,
    seeds: int | None,
    size: str | None,
    default_seeds: int,
    cache_name: str | None = None,
) -> Run:
    """The size (``size`` wins over ``quick``; full by default), the seed count (2 at the quick
    size, else ``default_seeds``), the folder ``OUT/TAG`` and the cache ``OUT/.cache/TAG`` of
    ``cache_name`` (an experiment that reads another's batches names it)."""
    t_start = time.perf_counter()
    size = check_size(size or ("quick" if quick else "full"))
    seeds = seeds or (2 if size == "quick" else default_seeds)
    folder = common.experiment_dir(out, tag(name, "default", size), False)
    cache = pathlib.Path(out) / ".cache" / tag(cache_name or name, "default", size)
    return Run(name, size, seeds, folder, cache, t_start)


def eval_config(size: str, base: slam.SlamConfig, **extra) -> dict:
    """The held-out evaluation's settings, for a result's ``config``."""
    return {
        "episodes": EVAL[size][0],
        "episode_length": EVAL[size][1] or base.scenario_config().episode_length,
        "key": "evaluation.heldout_key(seed)",
        **extra,
    }


def finish(run: Run, result: dict, config: dict, walls: dict) -> pathlib.Path:
    """Stamp ``result`` (the parts' wall times ``walls``, this process's, provenance), write
    ``NAME.json`` in the run's folder and print its claims. -> the folder."""
    total = time.perf_counter() - run.t_start
    result["wall_s_by_part"] = walls
    result["wall_s_this_process"] = total
    # a resumed run's wall time: its parts (some from the cache), plus this process's overhead
    wall = sum(walls.values()) + max(0.0, total - sum(walls.values()))
    result = provenance.stamp(result, config, run.seeds, wall)
    common.save(run.folder, run.name, result)
    print_claims(result)
    return run.folder


def worlds(seeds) -> list[dict]:
    """Seed s's scenario overrides: its own world (GU layout, shadowing, traffic)."""
    return [{"world_seed": int(s)} for s in seeds]


def real_params(
    cfg: slam.SlamConfig, observation: str, seeds, variants: Sequence[dict] | None = None
):
    """The real env and its params for runs with per-run ``seeds`` [R] (repeats allowed) and
    per-run scenario ``variants`` [R] (e.g. ``{"jam_scheme": ...}``; None: none): run i's params
    are ``cfg.scenario``, then ``variants[i]``, then the world of ``seeds[i]``.
    -> (env, EnvParams with a leading run axis [R])."""
    env, _ = jaxdt.make("SecureUAV-v0", **{**cfg.scenario, "observation": observation})
    variants = [{}] * len(seeds) if variants is None else list(variants)
    if len(variants) != len(seeds):
        raise ValueError(f"variants: {len(variants)} given for {len(seeds)} runs")
    scen = [
        scenario_configs(env, cfg, worlds([s]), 1, {**v, "observation": observation})[0]
        for s, v in zip(seeds, variants)
    ]
    return env, _stack([env.make_params(c) for c in scen])


def evaluate(
    cfg: slam.SlamConfig,
    pcfg,
    observation: str,
    actor,
    seeds,
    size: str,
    variants: Sequence[dict] | None = None,
    metrics: Sequence[str] = evaluation.METRICS,
) -> dict:
    """Held-out evaluation of runs with per-run ``seeds`` [R] (repeats allowed: a seed's methods
    or schemes) and optional per-run scenario ``variants`` [R], reporting ``metrics`` ("reward"
    or the env's info keys).

    actor: actor parameters with a leading run axis [R, ...]; observation: the runs'
    ``SlamConfig.observation`` (the scenario's for DT methods, "ideal" for Ideal PPO). Run i
    meets the world of ``seeds[i]`` (under ``variants[i]``) and the E episodes of
    ``heldout_key(seeds[i])``. -> ``evaluation.evaluate_batch``'s dict (per-run
    values [R])."""
    episodes, length = EVAL[check_size(size)]
    env, params = real_params(cfg, observation, seeds, variants)
    keys = jnp.stack([evaluation.heldout_key(int(s)) for s in seeds])
    acts = evaluation.acts_for(env, env.default_params, pcfg)
    return evaluation.evaluate_batch(
        env,
        params,
        acts,
        actor,
        keys,
        episodes=episodes,
        episode_length=length,
        params_axis=0,
        metrics=tuple(metrics),
    )


def values(ev: dict, metric: str = "secure_throughput") -> dict:
    """Per-run values of ``metric`` in an evaluation: {"greedy": [R], "sampled": [R]} as lists."""
    return {m: np.asarray(ev[m][metric]["values"], float).tolist() for m in evaluation.MODES}


def ci(values) -> dict:
    """{"mean", "ci95"} of per-seed values (t interval)."""
    mean, half = stats.mean_ci(np.asarray(values, float))
    return {"mean": float(mean), "ci95": float(half)}


def mean_ci_n(values) -> dict:
    """``ci`` over the finite values, with how many there were (None where there are none)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"mean": None, "ci95": None, "n": 0}
    mean, half = stats.mean_ci(v)
    return {"mean": float(mean), "ci95": float(half), "n": int(v.size)}


def eval_entry(per: dict) -> dict:
    """A method's ``"eval"`` entry from its per-seed values {"greedy": [S], "sampled": [S]}:
    mean ± CI of each mode and of the per-seed gap greedy - sampled."""
    gap = np.asarray(per["greedy"]) - np.asarray(per["sampled"])
    return {mode: ci(per[mode]) for mode in evaluation.MODES} | {"gap": ci(gap)}


def seeds_needed(sd: float, effect: float | None) -> int | None:
    """Seeds a paired t-test (alpha 0.05, power 0.8) needs for ``effect`` at the observed sd,
    never fewer than MIN_SEEDS; None when the pilot cannot say (n < 2, no effect)."""
    if effect is None or not math.isfinite(sd) or not math.isfinite(effect) or effect == 0:
        return None
    try:
        return stats.seeds_needed(sd, effect, minimum=MIN_SEEDS, maximum=100_000)
    except ValueError:  # more than the maximum
        return None


def _paired(a_vals, b_vals, **kwargs) -> dict:
    """``stats.paired``; where its min_detectable_effect fails (scipy's noncentral t returns nan
    at 1 degree of freedom for the large noncentrality that power 0.8 needs with 2 seeds), the
    claim is kept with ``min_detectable_effect: None`` instead of losing the whole run."""
    try:
        return stats.paired(a_vals, b_vals, **kwargs)
    except ValueError:
        mde = stats.min_detectable_effect
        stats.min_detectable_effect = lambda *a, **k: None
        try:
            return stats.paired(a_vals, b_vals, **kwargs)
        finally:
            stats.min_detectable_effect = mde


def claim(
    a_vals,
    b_vals,
    *,
    text: str,
    paper: str,
    a: str,
    b: str,
    metric: str,
    direction: int,
    paper_fraction: float | None = None,
) -> dict:
    """``stats.paired`` on per-seed values a [S], b [S] (seeds where either is not finite are
    dropped, and ``n`` says how many remain), with the paper's statement and the seeds needed.

    paper_fraction: the paper's effect relative to b (+0.086 for "+8.6%", -0.12 for "12% fewer");
    seeds_needed then detects that effect at the observed paired sd. Claims the paper states
    without a size (orderings) use the observed difference instead; ``seeds_needed_basis`` says
    which."""
    a_vals, b_vals = np.asarray(a_vals, float), np.asarray(b_vals, float)
    keep = np.isfinite(a_vals) & np.isfinite(b_vals)
    a_vals, b_vals = a_vals[keep], b_vals[keep]
    out = _paired(
        a_vals, b_vals, claim=text, metric=metric, a_name=a, b_name=b, direction=direction
    )
    sd = stats.paired_sd(a_vals, b_vals)
    if paper_fraction is not None and b_vals.size:
        effect = stats.relative_effect(paper_fraction, b_vals)
        basis = f"the paper's effect, {paper_fraction:+.1%} of {b}"
    else:
        effect = out["diff_mean"] if a_vals.size else None
        basis = "the observed difference (the paper gives no size)"
    return {
        **out,
        "paper": paper,
        "direction": direction,
        "paired_sd": sd if math.isfinite(sd) else None,
        "effect_for_seeds_needed": effect,
        "seeds_needed_basis": basis,
        "seeds_needed": seeds_needed(sd, effect),
    }


def print_claims(result: dict) -> None:
    for c in result["claims"]:
        half = "n/a" if c["diff_ci95"] is None else f"{c['diff_ci95']:.3f}"
        print(
            f"  {c['claim']}: {c['a']} - {c['b']} = {c['diff_mean']:+.3f} ± {half} "
            f"(n={c['n']}) -> {c['verdict']}; seeds needed {c['seeds_needed']}"
        )


__all__ = [
    "EVAL",
    "MIN_SEEDS",
    "SIZES",
    "Run",
    "check_size",
    "ci",
    "claim",
    "eval_config",
    "eval_entry",
    "evaluate",
    "finish",
    "mean_ci_n",
    "print_claims",
    "real_params",
    "seeds_needed",
    "start",
    "tag",
    "values",
    "worlds",
]
