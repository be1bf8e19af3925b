"""Statistics over seeds: means with Student-t confidence intervals (scipy.stats)."""

from __future__ import annotations

import numpy as np
from scipy import stats


def mean_ci(values, axis: int = 0, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Mean and CI half-width over ``axis`` (seeds): t_{n-1} * sd / sqrt(n); 0 for one seed."""
    v = np.asarray(values, float)
    n = v.shape[axis]
    mean = v.mean(axis=axis)
    if n < 2:
        return mean, np.zeros_like(mean)
    t = stats.t.ppf(0.5 + confidence / 2, n - 1)
    return mean, t * v.std(axis=axis, ddof=1) / np.sqrt(n)


__all__ = ["mean_ci"]
