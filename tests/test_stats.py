"""jaxdt.stats against scipy.stats directly and hand-checked datasets."""

import math

import numpy as np
import pytest
from scipy import stats as sps

from jaxdt import stats


def test_mean_ci_uses_the_exact_t_quantile():
    rng = np.random.default_rng(0)
    for n in (2, 3, 5, 11, 16, 31, 64):
        v = rng.normal(size=n)
        mean, half = stats.mean_ci(v)
        assert mean == pytest.approx(v.mean())
        expected = sps.t.ppf(0.975, n - 1) * v.std(ddof=1) / math.sqrt(n)
        assert half == pytest.approx(expected, rel=1e-12)
    # other confidence levels and axes
    v = rng.normal(size=(7, 3))
    mean, half = stats.mean_ci(v, axis=0, confidence=0.9)
    assert mean.shape == half.shape == (3,)
    np.testing.assert_allclose(half, sps.t.ppf(0.95, 6) * v.std(axis=0, ddof=1) / math.sqrt(7))
    mean, half = stats.mean_ci(v.T, axis=1)
    assert mean.shape == (3,)


def test_mean_ci_of_one_value_has_no_width():
    mean, half = stats.mean_ci([2.5])
    assert float(mean) == 2.5 and float(half) == 0.0


def test_paired_matches_a_hand_computed_test():
    # differences 1, 2, 3: mean 2, sd 1, t = 2 / (1 / sqrt 3) = 2 sqrt 3 on 2 dof
    b = np.array([10.0, 20.0, 30.0])
    a = b + np.array([1.0, 2.0, 3.0])
    out = stats.paired(a, b, claim="c", metric="m", a_name="A", b_name="B")
    assert set(out) == set(stats.CLAIM_KEYS)
    assert out["n"] == 3 and out["diff_mean"] == pytest.approx(2.0)
    t = 2.0 * math.sqrt(3.0)
    assert out["p_value"] == pytest.approx(2.0 * sps.t.sf(t, 2), rel=1e-10)
    # the t distribution on 2 dof in closed form: P(|T| > t) = 1 - t / sqrt(t^2 + 2)
    assert out["p_value"] == pytest.approx(1.0 - math.sqrt(6.0 / 7.0), rel=1e-10)
    assert out["diff_ci95"] == pytest.approx(sps.t.ppf(0.975, 2) / math.sqrt(3.0))
    assert out["verdict"] == "undecided"  # p > 0.05: the CI 2 ± 2.48 contains 0


def test_verdicts_follow_the_ci_and_the_papers_direction():
    rng = np.random.default_rng(1)
    b = rng.normal(size=16)
    a = b + 1.0 + 0.1 * rng.normal(size=16)
    up = stats.paired(a, b, claim="a>b", metric="m", a_name="a", b_name="b", direction=+1)
    down = stats.paired(a, b, claim="a<b", metric="m", a_name="a", b_name="b", direction=-1)
    assert up["verdict"] == "reproduced" and down["verdict"] == "contradicted"
    assert up["p_value"] == pytest.approx(sps.ttest_rel(a, b).pvalue)
    noise = stats.paired(
        b + 0.01 * rng.normal(size=16), b, claim="x", metric="m", a_name="a", b_name="b"
    )
    assert noise["verdict"] == "undecided"
    # the CI excludes 0 exactly when p < alpha (two-sided t test and t interval agree)
    for out in (up, down, noise):
        excludes = abs(out["diff_mean"]) > out["diff_ci95"]
        assert excludes == (out["p_value"] < 0.05)


def test_zero_variance_and_single_seed():
    b = np.arange(5.0)
    same = stats.paired(b + 0.5, b, claim="c", metric="m", a_name="a", b_name="b")
    assert same["p_value"] == 0.0 and same["diff_ci95"] == 0.0 and same["verdict"] == "reproduced"
    equal = stats.paired(b, b, claim="c", metric="m", a_name="a", b_name="b")
    assert equal["p_value"] == 1.0 and equal["verdict"] == "undecided"
    assert equal["min_detectable_effect"] == 0.0
    one = stats.paired([3.0], [1.0], claim="c", metric="m", a_name="a", b_name="b")
    assert one["verdict"] == "undecided" and one["p_value"] is None and one["diff_ci95"] is None
    with pytest.raises(ValueError):
        stats.paired([1.0, 2.0], [1.0], claim="c", metric="m", a_name="a", b_name="b")


def test_power_is_the_noncentral_t():
    n, effect, sd = 10, 0.5, 1.0
    crit = sps.t.ppf(0.975, n - 1)
    nc = effect * math.sqrt(n) / sd
    expected = sps.nct.sf(crit, n - 1, nc) + sps.nct.cdf(-crit, n - 1, nc)
    assert stats.paired_power(n, effect, sd) == pytest.approx(expected)
    assert stats.paired_power(n, 0.0, sd) == pytest.approx(0.05)


@pytest.mark.parametrize("effect, sd", [(0.5, 1.0), (0.2, 1.0), (1.0, 0.3), (-0.37, 1.4)])
def test_seeds_needed_is_the_smallest_n_with_power(effect, sd):
    n = stats.seeds_needed(sd, effect)
    assert stats.paired_power(n, effect, sd) >= 0.8
    assert n == 2 or stats.paired_power(n - 1, effect, sd) < 0.8
    # standardized effect 0.5: the textbook paired-t sample size is 34
    if (effect, sd) == (0.5, 1.0):
        assert n == 34
    assert stats.seeds_needed(sd, effect, minimum=16) == max(n, 16)


def test_min_detectable_effect_inverts_the_power():
    for n, sd in ((5, 1.0), (16, 0.42), (64, 3.0)):
        mde = stats.min_detectable_effect(n, sd)
        assert stats.paired_power(n, mde, sd) == pytest.approx(0.8, abs=1e-8)
        # between the normal approximation and the crude t+t one
        approx = (sps.t.ppf(0.975, n - 1) + sps.t.ppf(0.8, n - 1)) * sd / math.sqrt(n)
        assert mde == pytest.approx(approx, rel=0.1)
    assert stats.min_detectable_effect(1, 1.0) is None


def test_relative_effect_and_paired_sd():
    assert stats.relative_effect(0.086, [4.0, 6.0]) == pytest.approx(0.43)
    assert stats.paired_sd([1.0, 3.0, 5.0], [0.0, 0.0, 0.0]) == pytest.approx(2.0)
