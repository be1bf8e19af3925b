"""The digital twin environment: the real env's API and network step, with modelled inputs.

``TwinUAV`` subclasses ``SecureUAV`` and replaces only its three hooks:
  channels     -> the channel map's posterior mean at the UAVs' and the EA-UAV's positions
                  (geometry-only LoS links are known exactly);
  follow       -> the EA-UAV's motion model (posterior mean displacement, speed-limited);
  arrival_rate -> the demand posterior's mean rate.
Everything else, (4)-(18) included, is ``jaxdt.envs.network.run_slot``, shared with the real env.
Each step reports the model mismatch c(x^(t)|f_t) (26), the GP predictive variance at the states
the step used, as ``info["mismatch"]``, and RPPO's bonus kappa * c (27), times the twin's
``bonus_scale`` (1 by default; r_ref / c_ref puts c on the reward's scale, [I-22]), as
``info["bonus"]``. The models live in ``params.twin``: a new twin (new buffer, new fit, new kappa
or scale) is new data, not a new compile.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxdt import physics
from jaxdt.config import EnvParams, ScenarioConfig
from jaxdt.envs import eavesdropper, network
from jaxdt.envs.secure_uav import EnvState, Exogenous, SecureUAV, bs_position
from jaxdt.envs.world import max_arrivals, sample_arrivals
from jaxdt.twin import models


@struct.dataclass
class TwinModel:
    """The twin's models (see jaxdt.twin.models); weights of the mismatch terms."""

    channel: models.ChannelMap
    motion: models.MotionModel
    demand: models.DemandPosterior
    channel_weight: jax.Array = 1.0  # relative weights of the two variance terms in c
    motion_weight: jax.Array = 1.0
    kappa: jax.Array = 0.0  # RPPO's kappa (27): info["bonus"] = kappa * bonus_scale * c
    # c's factor in the bonus: 1 = the raw standardised variance (SlamConfig.bonus_scale="none");
    # r_ref / c_ref puts c on r_c's scale ("reward", [I-22]); data, so no recompile
    bonus_scale: jax.Array = 1.0
    # c_ref: c at a state the twin knows nothing about, the GPs' prior variances (amplitude^2
    # of each, weighted as in c), set by the fit
    prior_mismatch: jax.Array = 1.0


class TwinUAV(SecureUAV):
    """SecureUAV with the hidden world replaced by the twin's models.

    sample_posterior: False (default) = every model's posterior mean. True = posterior samples:
    each gain from its marginal N(mean, var * y_std_q^2) (dB), the EA-UAV's displacement from
    N(mean, var * y_std^2), and each GU's arrival rate from its Gamma posterior, every step.
    """

    def __init__(self, cfg: ScenarioConfig | None = None, sample_posterior: bool = False):
        super().__init__(cfg)
        self.sample_posterior = sample_posterior

    def __hash__(self) -> int:
        return hash((type(self), self.cfg, self.sample_posterior))

    def __eq__(self, other) -> bool:
        return type(self) is type(other) and (self.cfg, self.sample_posterior) == (
            other.cfg,
            other.sample_posterior,
        )

    @property
    def name(self) -> str:
        return "SecureUAV-Twin-v0"

    def make_params(self, cfg: ScenarioConfig, twin: TwinModel | None = None) -> EnvParams:
        """Params with the twin's models; the real world is blanked so nothing hidden leaks in."""
        params = super().make_params(cfg)
        blank = jax.tree.map(jnp.zeros_like, params.world)
        if twin is not None:  # weights as float32 arrays: a Python float would be another jit key
            f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
            twin = twin.replace(
                channel_weight=f32(twin.channel_weight),
                motion_weight=f32(twin.motion_weight),
                kappa=f32(twin.kappa),
                bonus_scale=f32(twin.bonus_scale),
                prior_mismatch=f32(twin.prior_mismatch),
            )
        return params.replace(world=blank, twin=twin)

    @property
    def default_params(self) -> EnvParams:
        return self.make_params(self.cfg)

    def bonus(self, mismatch: jax.Array, params: EnvParams) -> jax.Array:
        """kappa * bonus_scale * c (27). kappa * 1 is kappa exactly, so the default scale gives
        bit for bit the unscaled bonus, and kappa = 0 gives exactly 0 at any finite scale."""
        return params.twin.kappa * params.twin.bonus_scale * mismatch

    # --- hooks --------------------------------------------------------------------------------
    def initial_gains_db(self, world, uav_pos, params: EnvParams) -> jax.Array:
        return models.query_channel(params.twin.channel, uav_pos)[0]

    def arrival_rate(self, state: EnvState, params: EnvParams) -> jax.Array:
        return params.twin.demand.mean

    def channels(self, state: EnvState, uav_pos, ea_pos, exo: Exogenous, params: EnvParams):
        rx = jnp.concatenate([uav_pos, ea_pos[None, :]], axis=0)
        gain_db, var = models.query_channel(params.twin.channel, rx)  # [Q, R], [R]
        gain_db = gain_db.T  # receiver-major [R, Q], as physics (the map's own layout: no copy)
        if self.sample_posterior:
            normals = jnp.concatenate(
                [exo.fading_uav[..., 0], exo.fading_ea[:, :1]], axis=1
            ).T  # [R, Q]
            sd = jnp.sqrt(var)[:, None] * params.twin.channel.y_std[None, :]
            gain_db = gain_db + sd * normals
        gain = physics.db_to_linear(gain_db)
        u2f, u2e = network.link_gains(uav_pos, ea_pos, params, bs_position(params))
        ch = network.Channels(g2u=gain[:-1], g2e=gain[-1], u2f=u2f, u2e=u2e)
        # mismatch where the UAVs measure: mean over the LE-UAVs of the channel GP's variance
        return ch, gain_db[:-1].T, params.twin.channel_weight * jnp.mean(var[:-1])

    def sample_exogenous(self, key: jax.Array, state: EnvState, params: EnvParams) -> Exogenous:
        if not self.sample_posterior:
            return super().sample_exogenous(key, state, params)
        k_rate, k_rest = jax.random.split(key)
        # a draw of each GU's rate from Gamma(shape, rate) by the Wilson-Hilferty cube-of-normal
        # approximation: branch-free (jax.random.gamma's rejection loop is slow under vmap) and
        # accurate once a GU has a few observations (shape >= 1)
        d = params.twin.demand
        z = jax.random.normal(k_rate, d.shape.shape)
        h = 1.0 / (9.0 * d.shape)
        rate = d.shape * jnp.maximum(1.0 - h + z * jnp.sqrt(h), 0.0) ** 3 / d.rate
        arrivals = sample_arrivals(k_rest, rate, params, max_arrivals(self.cfg))
        return super().sample_exogenous(k_rest, state, params).replace(arrivals=arrivals)

    def follow(self, state: EnvState, uav_pos, dec, params: EnvParams, bs, exo=None):
        # dec.jam: who jams this slot, committed before the EA-UAV moves (a mode-aware model's
        # inputs; a mode-blind one ignores it)
        disp, var = models.predict_motion(
            params.twin.motion, state.ea_pos, uav_pos, params.area_size, dec.jam
        )
        if self.sample_posterior:
            # injected normals the channel draw does not use (it takes the [..., 0] parts)
            z = jnp.stack([exo.fading_uav[0, 0, 1], exo.fading_ea[0, 1]])
            disp = disp + jnp.sqrt(var) * params.twin.motion.gp.y_std * z
        pos = eavesdropper.limit_step(state.ea_pos, state.ea_pos + disp, params)
        return pos, params.twin.motion_weight * var, jnp.zeros(())
