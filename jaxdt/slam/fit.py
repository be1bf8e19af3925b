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


def make_fit(
    area_size: float,
    grid_size: int,
    gp_steps: int,
    motion_capacity: int,
    motion_modes: bool = False,
):
    """-> ``fit(buf, counts, prior, warm) -> (TwinModel (kappa 0), warm', samples [])``.

    motion_modes: the EA-motion GP also takes the LE-UAVs' jamming modes of each transition
    (``ChannelSample.jam``) as inputs [I-23]; static (it changes the input dimension).
    The TwinModel's ``prior_mismatch`` is c_ref of [I-22]: c where the twin has no data.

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
        jam = f64(p.jam[idx]) if motion_modes else None
        x = models.motion_inputs(ea_prev, uav_pos, area_size, jam)
        motion = gpr.fit_arrays(x, ea_pos - ea_prev, keep[idx], key, None, num_steps=gp_steps)
        demand = models.update_demand(prior, counts[0], counts[1])
        # c_ref: each GP's latent variance far from its data is its prior variance amplitude^2
        # (standardised units), and c sums the two terms with unit weights (TwinUAV.channels,
        # .follow); the fit keeps both weights at 1
        prior_mismatch = gp.params.amplitude**2 + motion.params.amplitude**2
        twin = TwinModel(
            channel=cmap,
            motion=models.MotionModel(gp=gpr.astype(motion, f32), modes=motion_modes),
            demand=jax.tree.map(lambda a: a.astype(f32), demand),
            channel_weight=jnp.ones((), f32),
            motion_weight=jnp.ones((), f32),
            kappa=jnp.zeros((), f32),
            bonus_scale=jnp.ones((), f32),
            prior_mismatch=prior_mismatch.astype(f32),
        )
        warm_next = (gp.params, gp.x_scale, gp.y_std)
        return twin, warm_next, jnp.sum(mask, dtype=jnp.int32)

    return fit


def reward_bonus_scale(rewards: jax.Array, prior_mismatch: jax.Array) -> jax.Array:
    """bonus_scale = r_ref / c_ref of [I-22], so that bonus = kappa * r_ref * c / c_ref.

    rewards: [..., T] the real per-slot rewards r_c (18) of the run's last deployment;
    prior_mismatch: [...] c_ref, the twin's c where it has no data (``TwinModel.prior_mismatch``).

    c / c_ref is the fraction of the prior variance the twin still has at a state: 1 where it has
    never been, 0 where it is certain. It uses the prior and not the mean c of a training, so the
    bonus still fades as the twin learns, which is what RPPO's bonus is for; a mean-c reference
    would renormalise that away. r_ref is the standard deviation of the real rewards over the
    last deployment: PPO learns from reward differences between states (a constant shift of the
    reward changes no advantage, up to the value baseline), so the spread, not the mean |r_c|,
    is what a state's bonus competes with; the real rewards, because those the twin is judged
    by, and the last deployment, because it is the deployed policy's own states. So kappa = 1
    makes an entirely unknown state worth one standard deviation of the real reward. A
    deployment whose rewards do not vary gives r_ref = 0 and no bonus: there is nothing on that
    scale to compare it with. -> [...] float32.
    """
    r_ref = jnp.std(jnp.asarray(rewards, jnp.float32), axis=-1)
    return (r_ref / jnp.asarray(prior_mismatch, jnp.float32)).astype(jnp.float32)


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


__all__ = ["channel_error_db", "make_fit", "reward_bonus_scale", "warm_to_host"]
