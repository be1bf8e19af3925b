"""jaxdt.rng.pair_normals: the slot's fading draws (prefix-consistent, standard normal, independent)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from jaxdt import rng


def rows(n: int) -> jax.Array:
    return jnp.arange(n, dtype=jnp.uint32)


def test_pairs_depend_on_their_cell_only_so_grids_are_prefix_consistent():
    key = jax.random.key(0)
    small = rng.pair_normals(key, rows(3), 5)
    big = rng.pair_normals(key, rows(4), 9)
    for a, b in zip(small, big):
        np.testing.assert_array_equal(a, b[:3, :5])
    # a row is its label, wherever it sits in the grid
    other = rng.pair_normals(key, jnp.array([7, 2], jnp.uint32), 5)
    np.testing.assert_array_equal(other[0][1], small[0][2])
    # another key: other draws
    assert not np.allclose(rng.pair_normals(jax.random.key(1), rows(3), 5)[0], small[0])


@pytest.mark.parametrize("impl", ["threefry2x32", "rbg"])
def test_pairs_are_independent_standard_normals(impl):
    key = jax.random.key(3, impl=impl)
    a, b = (np.asarray(x, np.float64).ravel() for x in rng.pair_normals(key, rows(200), 500))
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(b))
    for x in (a, b):
        assert abs(x.mean()) < 0.01 and abs(x.std() - 1.0) < 0.01
        assert stats.kstest(x, "norm").pvalue > 1e-3
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.01  # the two components of a pair
    assert abs(np.corrcoef(a[:-1], a[1:])[0, 1]) < 0.01  # neighbouring cells
    # |h|^2 of CN(0, 1) = (a^2 + b^2) / 2 is Exp(1): the property the Rician fading relies on
    assert stats.kstest(0.5 * (a * a + b * b), "expon").pvalue > 1e-3


def test_pairs_under_vmap_match_one_at_a_time():
    keys = jax.random.split(jax.random.key(5), 4)
    batched = jax.jit(jax.vmap(lambda k: rng.pair_normals(k, rows(3), 6)))(keys)
    for i in range(4):
        one = rng.pair_normals(keys[i], rows(3), 6)
        for a, b in zip(batched, one):
            np.testing.assert_allclose(a[i], b, rtol=1e-6, atol=1e-6)
