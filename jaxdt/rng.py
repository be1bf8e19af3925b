"""Random draws of any shape, drawn flat and reshaped.

On the CPU under vmap, ``jax.random.normal(key, (30, 3, 2))`` measured several times slower than
``jax.random.normal(key, (180,)).reshape(30, 3, 2)`` (same bits, a different layout of the
threefry output; docs/PERFORMANCE.md). Every per-step draw in jaxdt goes through here.
"""

from __future__ import annotations

import math

import jax
import jax.extend.random as jex_random
import jax.numpy as jnp


def normal(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    return jax.random.normal(key, (math.prod(shape),)).reshape(shape)


def uniform(
    key: jax.Array, shape: tuple[int, ...], minval=0.0, maxval=1.0, dtype=None
) -> jax.Array:
    kw = {} if dtype is None else {"dtype": dtype}
    return jax.random.uniform(key, (math.prod(shape),), minval=minval, maxval=maxval, **kw).reshape(
        shape
    )


def pair_normals(key: jax.Array, rows: jax.Array, num_cols: int) -> tuple[jax.Array, jax.Array]:
    """Standard normal pairs, one per cell (r, c) of a grid: -> (first [R, C], second [R, C]).

    rows: [R] uint32 row labels. The pair at (row label r, column c) is a function of
    (key, r, c) alone: a threefry2x32 hash of the counter (r, c) gives its two 32-bit words,
    Box-Muller turns them into two independent N(0, 1). So the draws are prefix-consistent in
    both axes (a grid with more rows or columns holds the same pairs in its first ones), which
    ``jax.random.normal`` cannot give in one call: its counter is the flat index.

    Why not ``jax.random``: its partitionable threefry spends one hash per 32-bit output and an
    ``erf_inv`` per normal, and per-row ``fold_in`` keys (the way to get the prefix property)
    vectorise over one row only. This is one hash per pair over the whole grid, returned as two
    planes (an interleaved [R, C, 2] output computes both transforms per element), measured
    several times cheaper per slot (docs/PERFORMANCE.md). The hash is JAX's own
    (``jax.extend.random.threefry_2x32``).
    """
    pair_key = jax.random.bits(key, (2,), jnp.uint32)  # any PRNG impl -> a threefry key pair
    num_rows = rows.shape[0]
    r = jnp.broadcast_to(rows.astype(jnp.uint32)[:, None], (num_rows, num_cols)).reshape(-1)
    c = jnp.broadcast_to(
        jnp.arange(num_cols, dtype=jnp.uint32)[None, :], (num_rows, num_cols)
    ).reshape(-1)
    words = jex_random.threefry_2x32(pair_key, jnp.concatenate([r, c]))  # [2 R C]: word 0s, word 1s
    # the top 23 bits as (m + 1/2) 2^-23: uniform on (0, 1), never 0 or 1, exact in float32
    u = ((words >> 9).astype(jnp.int32).astype(jnp.float32) + 0.5) * (2.0**-23)
    u1 = u[: num_rows * num_cols].reshape(num_rows, num_cols)
    u2 = u[num_rows * num_cols :].reshape(num_rows, num_cols)
    radius = jnp.sqrt(-2.0 * jnp.log(u1))  # Box & Muller (1958)
    angle = (2.0 * jnp.pi) * u2
    return radius * jnp.cos(angle), radius * jnp.sin(angle)
