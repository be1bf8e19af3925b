"""Jittable spaces with the gymnax interface (``sample(key)``, ``contains(x)``, ``shape``, ``dtype``).

gymnax's own spaces would make gymnax a run-time dependency and have no multi-categorical
space, which the hybrid UAV action needs (one next hop per UAV, one association per GU).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxdt import rng


class Space:
    def sample(self, key: jax.Array) -> Any:  # noqa: D401 - interface
        """A uniformly drawn member of the space."""
        raise TypeError(f"{type(self).__name__} does not define sample")

    def contains(self, x: Any) -> jax.Array:
        raise TypeError(f"{type(self).__name__} does not define contains")


class Discrete(Space):
    """Integers ``0 .. n-1`` (a scalar)."""

    def __init__(self, n: int, dtype=jnp.int32):
        if n < 1:
            raise ValueError(f"Discrete: n={n} must be >= 1")
        self.n, self.shape, self.dtype = int(n), (), dtype

    def __repr__(self) -> str:
        return f"Discrete({self.n})"

    def sample(self, key):
        return jax.random.randint(key, (), 0, self.n, dtype=self.dtype)

    def contains(self, x):
        x = jnp.asarray(x)
        return jnp.logical_and(x >= 0, x < self.n) & (x == jnp.round(x))


class MultiDiscrete(Space):
    """An integer array whose entry ``i`` lies in ``0 .. nvec[i]-1``."""

    def __init__(self, nvec, dtype=jnp.int32):
        self.nvec = np.asarray(nvec, dtype=np.int32)
        if self.nvec.size == 0 or (self.nvec < 1).any():
            raise ValueError(
                f"MultiDiscrete: every entry of nvec={self.nvec.tolist()} must be >= 1"
            )
        self.shape, self.dtype = self.nvec.shape, dtype

    def __repr__(self) -> str:
        return f"MultiDiscrete(shape={self.shape}, max={int(self.nvec.max())})"

    def sample(self, key):
        u = rng.uniform(key, self.shape)
        return jnp.minimum(jnp.floor(u * self.nvec), self.nvec - 1).astype(self.dtype)

    def contains(self, x):
        x = jnp.asarray(x)
        return jnp.all((x >= 0) & (x < self.nvec) & (x == jnp.round(x)))


class Box(Space):
    """A real array in ``[low, high]`` (elementwise)."""

    def __init__(self, low, high, shape: tuple[int, ...], dtype=jnp.float32):
        self.low, self.high, self.shape, self.dtype = low, high, tuple(shape), dtype

    def __repr__(self) -> str:
        return f"Box(shape={self.shape})"

    def sample(self, key):
        return rng.uniform(key, self.shape, self.low, self.high, self.dtype)

    def contains(self, x):
        x = jnp.asarray(x)
        return jnp.all(jnp.isfinite(x) & (x >= self.low) & (x <= self.high))


class Dict(Space):
    """A dictionary of spaces; samples are dicts with the same keys."""

    def __init__(self, spaces: Mapping[str, Space]):
        self.spaces = dict(spaces)

    def __repr__(self) -> str:
        return "Dict(" + ", ".join(f"{k}={v!r}" for k, v in self.spaces.items()) + ")"

    def sample(self, key):
        keys = jax.random.split(key, len(self.spaces))
        return {k: s.sample(kk) for (k, s), kk in zip(self.spaces.items(), keys)}

    def contains(self, x):
        if set(x) != set(self.spaces):
            return jnp.asarray(False)
        return jnp.all(jnp.stack([jnp.asarray(s.contains(x[k])) for k, s in self.spaces.items()]))
