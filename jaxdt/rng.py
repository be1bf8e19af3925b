"""Random draws of any shape, drawn flat and reshaped.

Measured with jax 0.11.2 on the CPU under vmap: ``jax.random.normal(key, (30, 3, 2))`` is ~9x
slower than ``jax.random.normal(key, (180,)).reshape(30, 3, 2)`` (same bits, different layout of
the threefry output). Every per-step draw in jaxdt goes through here.
"""

from __future__ import annotations

import math

import jax


def normal(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    return jax.random.normal(key, (math.prod(shape),)).reshape(shape)


def uniform(key: jax.Array, shape: tuple[int, ...], minval=0.0, maxval=1.0, dtype=None) -> jax.Array:
    kw = {} if dtype is None else {"dtype": dtype}
    return jax.random.uniform(key, (math.prod(shape),), minval=minval, maxval=maxval, **kw).reshape(shape)
