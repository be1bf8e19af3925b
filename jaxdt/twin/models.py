"""What the digital twin models (Sec. V-A): the channel map, the EA-UAV's motion, the GUs' demand.

Each model is a pytree with fixed shapes, so a twin rebuilt from a new fusion buffer reuses every
compiled rollout. Each reports its uncertainty:

* ``ChannelMap``: for every GU q, the log channel gain (dB) as a function of the measuring UAV's
  2-D position, a multi-output GPR (one Cholesky factor for all Q GUs, (23)-(26)); for rollouts the
  posterior mean and variance are precomputed on a G x G grid over the area and interpolated
  bilinearly (``interpolation_error`` measures what that costs against the exact posterior).
* ``MotionModel``: the EA-UAV's displacement over one slot as a GPR of its position and the
  LE-UAVs' positions (the paper's "trajectory points of the EA-UAV"), optionally also of the
  LE-UAVs' jamming modes (``modes=True``, [I-23]).
* ``DemandPosterior``: a Gamma-Poisson posterior per GU on its arrival rate, updated from the
  packet counts that served GUs report (the paper's Bayesian demand model).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxdt.twin import gpr

# --- channel map -----------------------------------------------------------------------------


@struct.dataclass
class ChannelMap:
    """mean_db: [G, G, Q] posterior mean of each GU's gain (dB) at grid nodes; var: [G, G] the
    latent predictive variance (26) in standardised units (shared by all GUs); y_std: [Q] each
    GU's target scale (dB), so var * y_std^2 is that GU's variance in dB^2; cell: [] grid step (m)."""

    mean_db: jax.Array
    var: jax.Array
    y_std: jax.Array
    cell: jax.Array


def grid_points(area_size: float, grid_size: int) -> np.ndarray:
    """Node coordinates of a G x G grid covering [0, area]^2, row-major (x fastest). -> [G*G, 2]."""
    g = np.linspace(0.0, area_size, grid_size)
    xx, yy = np.meshgrid(g, g, indexing="xy")
    return np.stack([xx.ravel(), yy.ravel()], axis=-1)


def fit_channel_map(X, Y, mask, area_size: float, grid_size: int = 48, **gp_options):
    """Fit the channel GPR on buffer samples and tabulate it on a grid.

    X: [C, 2] UAV positions (m); Y: [C, Q] measured gains (dB); mask: [C] valid samples.
    -> (ChannelMap (float32), the exact GPModel (float64)).
    """
    model = gpr.fit(X, Y, mask, **gp_options)
    nodes = grid_points(area_size, grid_size)
    mean, var = gpr.predict(model, nodes)
    q = np.asarray(Y).shape[1]
    cmap = ChannelMap(
        mean_db=jnp.asarray(np.asarray(mean).reshape(grid_size, grid_size, q), jnp.float32),
        var=jnp.asarray(np.asarray(var).reshape(grid_size, grid_size), jnp.float32),
        y_std=jnp.asarray(np.asarray(model.y_std), jnp.float32),
        cell=jnp.asarray(area_size / (grid_size - 1), jnp.float32),
    )
    return cmap, model


def bilinear(table: jax.Array, pos: jax.Array, cell: jax.Array) -> jax.Array:
    """Interpolate a grid table [G, G, ...] (row = y, column = x) at positions pos [R, 2]. -> [R, ...]."""
    g = table.shape[0]
    u = jnp.clip(pos / cell, 0.0, g - 1.0)
    i0 = jnp.clip(jnp.floor(u).astype(jnp.int32), 0, g - 2)
    w = u - i0  # [R, 2] fractional parts (x, y)
    ix, iy = i0[:, 0], i0[:, 1]
    extra = (1,) * (table.ndim - 2)
    wx = w[:, 0].reshape((-1,) + extra)
    wy = w[:, 1].reshape((-1,) + extra)
    return (
        table[iy, ix] * (1 - wx) * (1 - wy)
        + table[iy, ix + 1] * wx * (1 - wy)
        + table[iy + 1, ix] * (1 - wx) * wy
        + table[iy + 1, ix + 1] * wx * wy
    )


def query_channel(cmap: ChannelMap, pos: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Channel-map posterior at receivers pos [R, 2]. -> (gain_db [Q, R], var [R] standardised)."""
    return bilinear(cmap.mean_db, pos, cmap.cell).T, bilinear(cmap.var, pos, cmap.cell)


def interpolation_error(
    cmap: ChannelMap, model, area_size: float, num: int = 2000, seed: int = 0
) -> dict:
    """Grid interpolation vs the exact posterior at uniformly drawn points (dB and variance)."""
    pts = np.random.default_rng(seed).uniform(0.0, area_size, (num, 2))
    mean, var = gpr.predict(model, pts)
    g_mean, g_var = query_channel(cmap, jnp.asarray(pts, jnp.float32))
    d_mean = np.abs(np.asarray(g_mean).T - np.asarray(mean))
    return {
        "mean_abs_db": float(d_mean.mean()),
        "max_abs_db": float(d_mean.max()),
        "var_abs": float(np.abs(np.asarray(g_var) - np.asarray(var)).mean()),
    }


# --- EA-UAV motion ---------------------------------------------------------------------------


@struct.dataclass
class MotionModel:
    """GPR of the EA-UAV's one-slot displacement (m) given its position and the LE-UAVs' offsets
    (and, with ``modes``, their jamming indicators).

    gp: a float32 GPModel over inputs [2 + 2Z] (``modes``: [2 + 3Z]) with outputs [2];
    modes: static, whether the inputs include the LE-UAVs' modes (it fixes the input dimension,
    so it is part of the compiled program, not data).
    """

    gp: gpr.GPModel
    modes: bool = struct.field(pytree_node=False, default=False)


def motion_inputs(ea_pos: jax.Array, uav_pos: jax.Array, area_size, jam=None) -> jax.Array:
    """[..., 2], [..., Z, 2] (and jam [..., Z] 0/1) -> [..., 2 + 2Z] (with jam: [..., 2 + 3Z])
    GP inputs: the EA's position and the LE-UAVs' offsets from it, over the area size, then who
    jams. Offsets, because a pursuer's motion depends on where the others are relative to it
    (absolute coordinates made the GP barely beat zero motion). The modes enter as 0/1 next to
    coordinates in [0, 1] and offsets in [-1, 1]: under the isotropic kernel one UAV switching
    mode is as far as crossing the area, so the fitted length scale decides how much the
    transitions of other mode patterns inform a prediction [I-23]."""
    offsets = (uav_pos - ea_pos[..., None, :]).reshape(uav_pos.shape[:-2] + (-1,))
    x = jnp.concatenate([ea_pos, offsets], axis=-1) / area_size
    if jam is None:
        return x
    return jnp.concatenate([x, jnp.asarray(jam, x.dtype)], axis=-1)


def fit_motion(
    ea_pos, uav_pos, ea_next, mask, area_size: float, jam=None, **gp_options
) -> MotionModel:
    """ea_pos [C, 2], uav_pos [C, Z, 2] (after the LE move of that slot), ea_next [C, 2], mask
    [C]; jam [C, Z]: the LE-UAVs' jamming indicators of that slot (given: a mode-aware model)."""
    jam_in = None if jam is None else jnp.asarray(jam)
    x = np.asarray(motion_inputs(jnp.asarray(ea_pos), jnp.asarray(uav_pos), area_size, jam_in))
    y = np.asarray(ea_next) - np.asarray(ea_pos)
    gp = gpr.astype(gpr.fit(x, y, mask, **gp_options), jnp.float32)
    return MotionModel(gp=gp, modes=jam is not None)


def predict_motion(
    model: MotionModel, ea_pos: jax.Array, uav_pos: jax.Array, area_size, jam=None
) -> tuple[jax.Array, jax.Array]:
    """One query inside a rollout: ea_pos [2], uav_pos [Z, 2], jam [Z] (used by a mode-aware
    model only, which needs it) -> (displacement [2] m, var [] standardised)."""
    if model.modes and jam is None:
        raise ValueError("this motion model takes the LE-UAVs' modes: pass jam [Z]")
    x = motion_inputs(ea_pos, uav_pos, area_size, jam if model.modes else None)
    mean, var = gpr.predict(model.gp, x[None, :])
    return mean[0], var[0]


# --- GU traffic demand -----------------------------------------------------------------------


@struct.dataclass
class DemandPosterior:
    """Gamma(shape, rate) posterior on each GU's Poisson arrival rate (packets/slot). shape, rate: [Q]."""

    shape: jax.Array
    rate: jax.Array

    @classmethod
    def prior(cls, num_gus: int, mean: float = 1.0, strength: float = 1.0) -> DemandPosterior:
        """A weak prior: mean ``mean`` packets/slot worth ``strength`` slots of observation."""
        return cls(shape=jnp.full((num_gus,), mean * strength), rate=jnp.full((num_gus,), strength))

    @property
    def mean(self) -> jax.Array:
        return self.shape / self.rate

    @property
    def variance(self) -> jax.Array:
        return self.shape / self.rate**2


def update_demand(
    post: DemandPosterior, packets: jax.Array, slots: jax.Array, forget: float = 1.0
) -> DemandPosterior:
    """Conjugate update from ``packets`` [Q] counted over ``slots`` [Q] slots of observation.

    ``forget`` < 1 discounts old evidence first (the demand drifts between hotspots).
    """
    return DemandPosterior(shape=forget * post.shape + packets, rate=forget * post.rate + slots)


def relative_error(true: jax.Array, pred: jax.Array) -> jax.Array:
    """The paper's mismatch metric (Sec. VI): mean_n |s_n - o_n| / |s_n|."""
    true = jnp.asarray(true)
    return jnp.mean(jnp.abs(true - jnp.asarray(pred)) / jnp.maximum(jnp.abs(true), 1e-12))
