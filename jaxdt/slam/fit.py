"""Refitting the twin (the intra-DT update of Algorithm 1): the channel-map and EA-motion GPRs
(23)-(26) on the fusion buffer, the demand posterior from the served GUs' counts.

``make_fit`` builds a pure function of ONE run's buffer; DT-SLAM vmaps it over seeds and jits
it inside ``jax.enable_x64`` (the GP fits in float64, everything the twin rolls out with is
float32). Every fill level and every round after the first shares one compile (the first round
is a cold start, a second program).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxdt.envs.twin import TwinModel
from jaxdt.envs.world import fading_free_gain_db
from jaxdt.twin import buffer as fusion
from jaxdt.twin import gpr, models

# The hyperparameter subset's key: fixed, so a refit depends on the data alone.
_SUBSET_KEY = 0


def make_fit(area_size: float, grid_size: int, gp_steps: int, motion_capacity: int):
    """-> ``fit(buf, counts, prior, warm) -> (TwinModel (kappa 0), warm', samples [])``.

    buf: a FusionBuffer of ChannelSamples [C, ...]; counts: [2, Q] packets and slots observed;
    prior: DemandPosterior [Q]; warm: None (cold start) or the channel GP's previous
    (GPParams, x_scale [], y_std [Q]) in float64. Call inside ``jax.enable_x64(True)``.
    """
    nodes = models.grid_points(area_size, grid_size)  # [G*G, 2]
    f32 = jnp.float32

    def fit(buf, counts, prior, warm):
        key = jax.random.PRNGKey(_SUBSET_KEY)
        f64 = lambda x: jnp.asarray(x, jnp.float64)  # noqa: E731
        # channel map: every GU's gain (dB) at the reporting UAV's position, one factor for all
        X, Y, mask = fusion.as_arrays(buf, lambda p: p.gains_db)
        gp = gpr.fit_arrays(f64(X), f64(Y), mask, key, warm, num_steps=gp_steps)
        mean, var = gpr.predict(gp, jnp.asarray(nodes, jnp.float64))
        q = Y.shape[-1]
        cmap = models.ChannelMap(
            mean_db=mean.reshape(grid_size, grid_size, q).astype(f32),
            var=var.reshape(grid_size, grid_size).astype(f32),
            y_std=gp.y_std.astype(f32),
            cell=jnp.asarray(area_size / (grid_size - 1), f32),
        )
        # EA motion: the most recent transitions, one per slot, motion_capacity of them
        keep = fusion.one_per_slot(buf)
        idx = jnp.argsort(-jnp.where(keep, buf.time, -1), stable=True)[:motion_capacity]
        p = buf.payload
        ea_prev, uav_pos, ea_pos = (
            f64(p.ea_prev[idx]),
            f64(p.uav_positions[idx]),
            f64(p.ea_pos[idx]),
        )
        x = models.motion_inputs(ea_prev, uav_pos, area_size)
        motion = gpr.fit_arrays(x, ea_pos - ea_prev, keep[idx], key, None, num_steps=gp_steps)
        demand = models.update_demand(prior, counts[0], counts[1])
        twin = TwinModel(
            channel=cmap,
            motion=models.MotionModel(gp=gpr.astype(motion, f32)),
            demand=jax.tree.map(lambda a: a.astype(f32), demand),
            channel_weight=jnp.ones((), f32),
            motion_weight=jnp.ones((), f32),
            kappa=jnp.zeros((), f32),
        )
        warm_next = (gp.params, gp.x_scale, gp.y_std)
        return twin, warm_next, jnp.sum(mask, dtype=jnp.int32)

    return fit


def channel_error_db(twin: TwinModel, real_params, key, num: int = 512) -> jax.Array:
    """Mean |true - twin| (dB) of the channel map at ``num`` uniform points, against the
    fading-free truth of the real world (traceable; float32). -> []."""
    pts = jax.random.uniform(key, (num, 2)) * real_params.area_size
    true_db = fading_free_gain_db(real_params.world, pts, real_params).T  # [Q, P], as the map
    pred, _ = models.query_channel(twin.channel, pts)
    return jnp.mean(jnp.abs(true_db - pred))


def warm_to_host(warm) -> tuple:
    """The GP warm start as float64 NumPy (it is checkpointed and fed back every round)."""
    return jax.tree.map(lambda a: np.asarray(a, np.float64), warm)


__all__ = ["channel_error_db", "make_fit", "warm_to_host"]
