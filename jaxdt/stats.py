"""Statistics of seed-level results: CIs, paired claims, power and seed counts (``scipy.stats``).

Why paired: seed s is the same world, keys and initial policy for every method compared at s, so
the per-seed difference a_s - b_s removes the between-seed variance the methods share. Each claim
of the paper is then a paired difference with a Student-t CI and a ``scipy.stats.ttest_rel``
p-value, and its verdict follows from where the CI lies relative to 0 in the paper's direction.

Power is exact: a two-sided paired t-test on n pairs whose differences have mean ``effect`` and
standard deviation ``sd`` rejects with probability

    P(|T| > t_{1-alpha/2, n-1}),  T ~ noncentral t(df = n - 1, nc = effect * sqrt(n) / sd)

(``scipy.stats.nct``), treating the pilot's ``sd`` as the true one. ``seeds_needed`` searches n
on that power, ``min_detectable_effect`` solves it for the effect (``scipy.optimize.brentq``).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import optimize
from scipy import stats as sps

VERDICTS = ("reproduced", "contradicted", "undecided")
# a table: one row per line reads better than one item per line
CLAIM_KEYS = (
    "claim", "a", "b", "metric", "diff_mean", "diff_ci95", "p_value", "n", "verdict",
    "min_detectable_effect",
)  # fmt: skip


def t_quantile(q: float, dof: int) -> float:
    """Student-t quantile ``scipy.stats.t.ppf(q, dof)``; nan for dof < 1."""
    return float(sps.t.ppf(q, dof)) if dof >= 1 else math.nan


def mean_ci(values, axis: int = 0, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Mean and CI half-width over ``axis`` (seeds or episodes).

    values: [..., n, ...] with n along ``axis``. -> (mean, half) with that axis removed; half =
    t_{(1+confidence)/2, n-1} * sd / sqrt(n) (sample sd, ddof=1). One value: half = 0 (no spread
    to estimate; callers that decide claims use ``paired``, which never decides from one seed).
    """
    v = np.asarray(values, float)
    n = v.shape[axis]
    mean = v.mean(axis=axis)
    if n < 2:
        return mean, np.zeros_like(mean)
    crit = t_quantile(0.5 + confidence / 2.0, n - 1)
    return mean, crit * v.std(axis=axis, ddof=1) / math.sqrt(n)


def paired_power(n: int, effect: float, sd: float, alpha: float = 0.05) -> float:
    """Power of a two-sided paired t-test at ``alpha`` on ``n`` pairs (exact noncentral t).

    effect: the true mean paired difference; sd: the true sd of the differences (> 0).
    """
    if n < 2:
        return 0.0
    if sd <= 0:
        return 1.0 if effect != 0 else alpha
    dof = n - 1
    crit = t_quantile(1.0 - alpha / 2.0, dof)
    nc = abs(effect) * math.sqrt(n) / sd
    return float(sps.nct.sf(crit, dof, nc) + sps.nct.cdf(-crit, dof, nc))


def seeds_needed(
    paired_sd: float,
    effect: float,
    alpha: float = 0.05,
    power: float = 0.8,
    minimum: int = 2,
    maximum: int = 1_000_000,
) -> int:
    """Smallest n >= ``minimum`` whose two-sided paired t-test detects ``effect`` with ``power``.

    paired_sd: the sd of the per-seed differences from a pilot; effect: the mean difference to
    detect (the paper's claim, e.g. ``relative_effect(0.086, b)``). Power grows with n, so n is
    found by doubling then bisection on ``paired_power``. Raises if even ``maximum`` is short.
    """
    if effect == 0:
        raise ValueError("effect must be nonzero: no n detects a zero difference")
    lo = max(int(minimum), 2)
    if paired_power(lo, effect, paired_sd, alpha) >= power:
        return lo
    hi = lo
    while paired_power(hi, effect, paired_sd, alpha) < power:
        lo, hi = hi, hi * 2
        if hi > maximum:
            if paired_power(maximum, effect, paired_sd, alpha) < power:
                raise ValueError(f"more than {maximum} seeds needed for effect {effect}")
            hi = maximum
            break
    while hi - lo > 1:  # invariant: power(lo) < target <= power(hi)
        mid = (lo + hi) // 2
        if paired_power(mid, effect, paired_sd, alpha) >= power:
            hi = mid
        else:
            lo = mid
    return hi


def min_detectable_effect(n: int, paired_sd: float, alpha: float = 0.05, power: float = 0.8):
    """Smallest |mean paired difference| a two-sided paired t-test at ``alpha`` on ``n`` pairs
    with difference sd ``paired_sd`` detects with probability ``power``: the exact noncentral-t
    power solved for the effect by ``scipy.optimize.brentq``. None for n < 2 or where scipy's
    noncentral t is undefined (n = 2); 0 when sd = 0."""
    if n < 2:
        return None
    if paired_sd <= 0:
        return 0.0

    def short(effect):
        return paired_power(n, effect, paired_sd, alpha) - power

    hi = paired_sd
    for _ in range(200):
        gap = short(hi)
        if not math.isfinite(gap):  # scipy's noncentral t gives NaN at 1 degree of freedom
            return None
        if gap >= 0:
            return float(optimize.brentq(short, 0.0, hi, xtol=1e-12 * paired_sd, rtol=1e-10))
        hi *= 2.0
    return None


def relative_effect(fraction: float, baseline) -> float:
    """A claim stated relative to b ("+8.6% secure throughput": ``fraction`` = 0.086) as an
    absolute mean difference: ``fraction * mean(baseline)``. baseline: [n] per-seed values of b."""
    return float(fraction * np.mean(np.asarray(baseline, float)))


def paired_sd(a, b) -> float:
    """Sample sd (ddof=1) of the per-seed differences a - b, both [n]; the pilot's input to
    ``seeds_needed``. nan for n < 2."""
    d = np.asarray(a, float) - np.asarray(b, float)
    return float(d.std(ddof=1)) if d.size >= 2 else math.nan


def paired(
    a,
    b,
    *,
    claim: str,
    metric: str,
    a_name: str,
    b_name: str,
    direction: int = +1,
    alpha: float = 0.05,
) -> dict:
    """One claim as a paired comparison of per-seed values a [n] and b [n] (seed s paired).

    direction: +1 if the paper says a > b, -1 if it says a < b. -> a JSON-ready dict with keys
    ``CLAIM_KEYS``: diff_mean = mean(a - b); diff_ci95 = the half-width of its (1 - alpha) t CI
    (95% at the default alpha); p_value from ``scipy.stats.ttest_rel`` (two-sided; with zero
    variance of the differences: 0 if they are all nonzero and equal, 1 if all 0); verdict
    "reproduced" if the CI excludes 0 on the paper's side, "contradicted" if it excludes 0 on
    the other side, else "undecided". min_detectable_effect (``min_detectable_effect``, power 0.8,
    in the metric's units) is reported for every verdict: for an undecided claim it is the
    smallest true difference this run would have detected. Fewer than 2 seeds: no CI, no p-value
    (None), always undecided.
    """
    if direction not in (1, -1):
        raise ValueError("direction must be +1 (paper: a > b) or -1 (paper: a < b)")
    a = np.asarray(a, float).reshape(-1)
    b = np.asarray(b, float).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"paired values need equal lengths, got {a.size} and {b.size}")
    d = a - b
    n = int(d.size)
    out = {"claim": claim, "a": a_name, "b": b_name, "metric": metric, "n": n}
    if n < 2:
        mean = float(d.mean()) if n else math.nan
        return {
            **out,
            "diff_mean": mean,
            "diff_ci95": None,
            "p_value": None,
            "verdict": "undecided",
            "min_detectable_effect": None,
        }
    mean = float(d.mean())
    sd = float(d.std(ddof=1))
    half = t_quantile(1.0 - alpha / 2.0, n - 1) * sd / math.sqrt(n)
    if sd == 0.0:  # ttest_rel divides by sd: the exact answer instead of a nan and a warning
        p = 1.0 if mean == 0.0 else 0.0
    else:
        p = float(sps.ttest_rel(a, b).pvalue)
    signed = direction * mean
    if signed - half > 0:
        verdict = "reproduced"
    elif signed + half < 0:
        verdict = "contradicted"
    else:
        verdict = "undecided"
    return {
        **out,
        "diff_mean": mean,
        "diff_ci95": float(half),
        "p_value": p,
        "verdict": verdict,
        "min_detectable_effect": min_detectable_effect(n, sd, alpha),
    }
