"""SecureUAV-v0: the paper's "real" environment (Sections III-IV), gymnax 1.x contract.

One slot: the LE-UAVs fly (t_f), the EA-UAV responds (follower), channels are drawn, then the
network step of ``jaxdt.envs.network.run_slot`` collects (t_c) and forwards (t_r) data.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxdt import physics, rng, spaces
from jaxdt.config import EnvParams, ScenarioConfig
from jaxdt.envs import actions, eavesdropper, network
from jaxdt.envs.environment import Environment
from jaxdt.envs.world import (
    World,
    arrival_rate,
    fading_free_gain_db,
    fixed_world,
    g2u_shadowing,
    max_arrivals,
    sample_arrivals,
    world_for_episode,
)

# a table: one row per line reads better than one item per line
INFO_KEYS = (
    "throughput", "eavesdropped", "secure_throughput", "generated", "collected", "delivered",
    "dropped", "queued", "buffered", "penalty_collision", "penalty_speed",
)  # fmt: skip


# ScenarioConfig fields that fix array shapes or code paths (the rest are data in EnvParams)
# a table: one row per line reads better than one item per line
STATIC_FIELDS = (
    "num_gus", "num_uavs", "follower", "ea_rings", "ea_angles", "ea_refine", "shadow_features",
    "num_hotspots", "observation", "association",
)  # fmt: skip


@struct.dataclass
class EnvState:
    """Per-environment state. Q GUs, Z LE-UAVs.

    time: [] slot index t; uav_pos: [Z, 2]; ea_pos: [2]; queue: [Q] W_q (Mbit); buffer: [Z] D_z;
    world: the hidden world; g2u_db: [Q, Z] the G2U gains (dB) the UAVs measured in the last
    slot (the twin's channel samples); rate_gu_e: [Q], rate_uu_e: [Z] last eavesdropping rates;
    since_served: [Q] slots since a LE-UAV last collected from GU q (0 at take-off), what the
    UAVs know of whom they served (``observation="served"`` shows it) [I-25].
    """

    time: jax.Array
    uav_pos: jax.Array
    ea_pos: jax.Array
    queue: jax.Array
    buffer: jax.Array
    world: World
    g2u_db: jax.Array
    rate_gu_e: jax.Array
    rate_uu_e: jax.Array
    since_served: jax.Array


@struct.dataclass
class Exogenous:
    """The random draws of one slot, injected so a reference can replay them exactly.

    fading_uav: [Q, Z, 2] and fading_ea: [Q, 2] standard normals of the Rician NLoS terms;
    arrivals: [Q] Mbit arriving at each GU (d_q in (12)).
    """

    fading_uav: jax.Array
    fading_ea: jax.Array
    arrivals: jax.Array


class SecureUAV(Environment):
    """LE-UAVs collect, relay and jam against an eavesdropping UAV. See docs/MODEL.md."""

    def __init__(self, cfg: ScenarioConfig | None = None, follower_apply: Callable | None = None):
        self.cfg = cfg or ScenarioConfig()
        if self.cfg.follower == "learned" and follower_apply is None:
            raise ValueError(
                "follower='learned' needs follower_apply=fn(follower_params, obs) -> move [2]"
            )
        self.follower_apply = follower_apply

    # jit treats the env as a static argument: hash/eq by configuration
    def __hash__(self) -> int:
        return hash((type(self), self.cfg, self.follower_apply))

    def __eq__(self, other: Any) -> bool:
        return type(self) is type(other) and (self.cfg, self.follower_apply) == (
            other.cfg,
            other.follower_apply,
        )

    @property
    def name(self) -> str:
        return "SecureUAV-v0"

    @property
    def default_params(self) -> EnvParams:
        return self.make_params(self.cfg)

    def make_params(self, cfg: ScenarioConfig) -> EnvParams:
        """Params of a scenario with the same static shape as this env (numeric fields may differ)."""
        for name in STATIC_FIELDS:
            if getattr(cfg, name) != getattr(self.cfg, name):
                raise ValueError(
                    f"{name}={getattr(cfg, name)!r} differs from this env's {getattr(self.cfg, name)!r}: "
                    "static fields fix shapes and code paths; build a new env with jaxdt.make instead"
                )
        params = cfg.params()
        return params.replace(world=fixed_world(cfg, params))

    # --- spaces ------------------------------------------------------------------------------
    def action_space(self, params: EnvParams | None = None) -> spaces.Dict:
        return actions.action_space(self.cfg)

    def action_mask(self, state: EnvState, params: EnvParams) -> dict:
        """Masks of the categorical heads (``ppo.make_train(action_mask_fn=env.action_mask)``):
        what GU/UAV padding makes meaningless is ruled out; all True without padding."""
        del state
        return actions.action_mask(params, self.cfg.association)

    def observation_space(self, params: EnvParams | None = None) -> spaces.Box:
        return spaces.Box(-jnp.inf, jnp.inf, (self.obs_size,))

    @property
    def obs_size(self) -> int:
        q, z = self.cfg.num_gus, self.cfg.num_uavs
        size = 2 * z + 2 + z + q * z + z * (z + 1) + 1
        extra = {"ideal": 2 * q, "served": q}.get(self.cfg.observation, 0)
        return size + extra

    # --- reset ---------------------------------------------------------------------------------
    def reset_env(self, key: jax.Array, params: EnvParams):
        k_world, k_uav, k_ea = jax.random.split(key, 3)
        q, z = self.cfg.num_gus, self.cfg.num_uavs
        world = world_for_episode(k_world, self.cfg, params)
        bs = bs_position(params)
        # LE-UAVs take off near the BS; the EA-UAV starts somewhere in the middle of the area.
        uav_pos = eavesdropper.clip_to_area(
            bs + rng.uniform(k_uav, (z, 2)) * 0.1 * params.area_size, params
        )
        ea_pos = (0.25 + 0.5 * jax.random.uniform(k_ea, (2,))) * params.area_size
        state = EnvState(
            time=jnp.asarray(0, jnp.int32),
            uav_pos=uav_pos,
            ea_pos=ea_pos,
            queue=jnp.full((q,), params.initial_queue_mbit) * params.gu_mask,
            buffer=jnp.zeros((z,)),
            world=world,
            g2u_db=self.initial_gains_db(world, uav_pos, params),
            rate_gu_e=jnp.zeros((q,)),
            rate_uu_e=jnp.zeros((z,)),
            since_served=jnp.zeros((q,)),
        )
        return self.get_obs(state, params), state

    # --- step ------------------------------------------------------------------------------------
    def sample_exogenous(self, key: jax.Array, state: EnvState, params: EnvParams) -> Exogenous:
        k_f, k_a = jax.random.split(key)
        q, z = self.cfg.num_gus, self.cfg.num_uavs
        arrivals = sample_arrivals(
            k_a, self.arrival_rate(state, params), params, max_arrivals(self.cfg)
        )
        # Materialise the draws: otherwise XLA fuses the normals' transform into the consumers of
        # their transposed [Q, Z, 2] layout (the channel gains), an unvectorised loop (measured
        # much faster with the barrier; docs/PERFORMANCE.md). Materialised as receiver-major
        # planes; the [Q, Z, 2] view below is only indexing, which XLA folds into the consumers.
        (re, im), arrivals = jax.lax.optimization_barrier(
            (link_fading_normals(k_f, q, z), arrivals)
        )
        return Exogenous(
            fading_uav=jnp.stack([re[:z].T, im[:z].T], axis=-1),
            fading_ea=jnp.stack([re[z], im[z]], axis=-1),
            arrivals=arrivals,
        )

    # --- hooks: what the twin replaces by its models -------------------------------------------
    def bonus(self, mismatch: jax.Array, params: EnvParams) -> jax.Array:
        """RPPO's exploration bonus kappa * c (27); the real env has no model, so none."""
        return jnp.zeros_like(mismatch)

    def initial_gains_db(self, world: World, uav_pos, params: EnvParams) -> jax.Array:
        """G2U gains (dB) [Q, Z] the UAVs measure at take-off (fading-free)."""
        return fading_free_gain_db(world, uav_pos, params).T

    def arrival_rate(self, state: EnvState, params: EnvParams) -> jax.Array:
        """lambda_q(t) [Q], mean packets per slot (the twin: its demand posterior)."""
        return arrival_rate(state.world, state.time, params)

    def channels(self, state: EnvState, uav_pos, ea_pos, exo: Exogenous, params: EnvParams):
        """The slot's channels at the new positions. -> (Channels, g2u_db [Q, Z] measured, mismatch []).

        Real env: path loss + hidden shadowing + Rician fading (3); the twin: its channel map.
        """
        rx = jnp.concatenate([uav_pos, ea_pos[None, :]], axis=0)
        shadow = g2u_shadowing(state.world, rx)
        fading = jnp.concatenate(  # [R, Q]: the channels are receiver-major (physics)
            [
                physics.rician_power(exo.fading_uav, params.rician_k_db).T,
                physics.rician_power(exo.fading_ea, params.rician_k_db)[None, :],
            ],
            axis=0,
        )
        gain, gain_db = physics.g2u_gain(
            rx,
            state.world.gu_pos,
            shadow,
            fading,
            params.altitude,
            params.ref_gain_db,
            params.alpha_g2u,
        )
        u2f, u2e = network.link_gains(uav_pos, ea_pos, params, bs_position(params))
        ch = network.Channels(g2u=gain[:-1], g2e=gain[-1], u2f=u2f, u2e=u2e)
        return ch, gain_db[:-1].T, jnp.zeros(())

    def step_env(self, key: jax.Array, state: EnvState, action: dict, params: EnvParams):
        exo = self.sample_exogenous(key, state, params)
        new_state, out, extras = self.transition(state, action, exo, params)
        info = {k: extras[k] for k in INFO_KEYS}
        info["ea_reward"] = extras["ea_reward"]
        info["mismatch"] = extras["mismatch"]
        info["bonus"] = extras["bonus"]
        info["jamming"] = extras["jamming"]
        obs = self.get_obs(new_state, params)
        return obs, new_state, extras["reward"], jnp.asarray(False), info

    def transition(self, state: EnvState, action: dict, exo: Exogenous, params: EnvParams):
        """The deterministic slot given its random draws. -> (state', SlotOutcome, scalars dict)."""
        if self.cfg.association == "max_weight":  # the env schedules, from what the UAVs know
            action = {**action, "schedule": self.schedule(state, action["mode"], params)}
        dec = actions.decode(action, params)
        bs = bs_position(params)
        arrivals = exo.arrivals * params.gu_mask  # padded GUs generate nothing
        max_step = params.v_max * params.t_fly
        uav_pos = fly(state.uav_pos, dec, params)
        ea_pos, ea_mismatch, ea_speeding = self.follow(state, uav_pos, dec, params, bs, exo)
        ch, g2u_db, ch_mismatch = self.channels(state, uav_pos, ea_pos, exo, params)
        out = network.run_slot(state.queue, state.buffer, dec, ch, arrivals, params)
        # penalties and reward (18); the follower's reward (19)
        r_f = physics.collision_penalty(uav_pos, params.d_min, params.uav_mask)
        r_v = physics.speed_penalty(dec.step, max_step)
        reward = physics.leader_reward(out.secure_throughput, r_f, r_v, params.mu1, params.mu2)
        p_e = physics.follower_penalty(
            ea_pos, uav_pos, ea_speeding, params.d_min, params.mu1, params.mu2, params.uav_mask
        )
        new_state = EnvState(
            time=state.time + 1,
            uav_pos=uav_pos,
            ea_pos=ea_pos,
            queue=out.queue,
            buffer=out.buffer,
            world=state.world,
            g2u_db=g2u_db,
            rate_gu_e=out.rate_gu_e,
            rate_uu_e=out.rate_uu_e,
            since_served=served_age(state.since_served, out.collected, params),
        )
        extras = {
            "throughput": out.throughput,
            "eavesdropped": out.eavesdropped,
            "secure_throughput": out.secure_throughput,
            "generated": jnp.sum(arrivals),
            "collected": jnp.sum(out.collected),
            "delivered": out.throughput,
            "dropped": jnp.sum(out.dropped),
            "queued": jnp.sum(out.queue),
            "buffered": jnp.sum(out.buffer),
            "penalty_collision": r_f,
            "penalty_speed": r_v,
            "reward": reward,
            "ea_reward": physics.follower_reward(out.eavesdropped, p_e, params.mu_e),
            # c(x^(t)|f_t) of (26) at the states this step used; 0 in the real env (RPPO, (27))
            "mismatch": ch_mismatch + ea_mismatch,
            "bonus": self.bonus(ch_mismatch + ea_mismatch, params),
            # how many UAVs are in jamming mode this slot (psi of (4)): the jamming-power study
            "jamming": jnp.sum(dec.jam * params.uav_mask),
        }
        return new_state, out, extras

    def follow(
        self, state: EnvState, uav_pos, dec: actions.Decoded, params: EnvParams, bs, exo=None
    ):
        """The EA-UAV's move after the leaders committed theirs.

        -> (position [2], mismatch [], speeding [] 0/1). Scripted and best-response followers
        respect (2b) by construction; only a learned one can request more than t_f v_m.
        """
        zero = jnp.zeros(())
        kind = self.cfg.follower
        if kind == "best_response":
            pos = eavesdropper.best_response(
                self.cfg,
                state.world,
                state.ea_pos,
                uav_pos,
                state.queue,
                state.buffer,
                dec,
                params,
                bs,
            )
            return pos, zero, zero
        if kind == "static":
            return state.ea_pos, zero, zero
        if kind == "patrol":
            return eavesdropper.patrol(state.ea_pos, state.time, params), zero, zero
        if kind == "follow_nearest":
            return eavesdropper.follow_nearest(state.ea_pos, uav_pos, params), zero, zero
        obs = eavesdropper.follower_observation(
            uav_pos, state.ea_pos, state.rate_gu_e, state.rate_uu_e, state.time, params
        )
        pos, speeding = eavesdropper.learned(
            self.follower_apply, params.follower_params, obs, state.ea_pos, params
        )
        return pos, zero, speeding

    def schedule(self, state: EnvState, mode: jax.Array, params: EnvParams) -> jax.Array:
        """``association="max_weight"``: this slot's schedule [Z] (0 idle, k = GU k-1) by
        max-weight over the last measured G2U rates and the service ages, for the UAVs that the
        modes leave serving [I-26]."""
        age = state.since_served / params.max_steps_in_episode
        rate = measured_rates(state, params)
        return actions.max_weight_schedule(rate, age, actions.serving_uavs(mode, params))

    # --- observation ---------------------------------------------------------------------------
    def get_obs(self, state: EnvState, params: EnvParams) -> jax.Array:
        """s^l(t) = {L, R, S, D} (Sec. IV-B), normalised. -> [obs_size] float32.

        L: all UAVs' positions / area; R: achievable G2U rates from the last channel measurements;
        S: achievable U2U/U2B rates at the current positions; D: buffers / D_x; t / T.
        ``observation='ideal'`` appends the true GU queues and arrival rates (Ideal PPO);
        ``observation='served'`` appends each GU's slots since it was last served / T [I-25].
        """
        p_uav = physics.dbm_to_watt(params.uav_power_dbm)
        noise = physics.dbm_to_watt(params.noise_dbm)
        bw = params.bandwidth_hz
        uav = params.uav_mask
        r = measured_rates(state, params)
        u2f, _ = network.link_gains(state.uav_pos, state.ea_pos, params, bs_position(params))
        s = physics.rate_mbps(p_uav * u2f, noise, bw) * (
            1.0 - jnp.eye(*u2f.shape, k=1)
        )  # no self-links
        s = s * uav[:, None] * jnp.concatenate([jnp.ones((1,)), uav])[None, :]
        parts = [
            (state.uav_pos * uav[:, None]).reshape(-1) / params.area_size,
            state.ea_pos / params.area_size,
            state.buffer / params.uav_buffer_mbit,
            r.reshape(-1) / params.rate_scale,
            s.reshape(-1) / params.rate_scale,
            jnp.reshape(state.time / params.max_steps_in_episode, (1,)),
        ]
        if self.cfg.observation == "ideal":
            rate = self.arrival_rate(state, params) * params.packet_mbit
            parts += [
                state.queue / params.uav_buffer_mbit,
                rate * params.gu_mask / params.rate_scale,
            ]
        elif self.cfg.observation == "served":
            parts.append(state.since_served / params.max_steps_in_episode)
        return jnp.concatenate([jnp.asarray(p, jnp.float32) for p in parts])


def measured_rates(state: EnvState, params: EnvParams) -> jax.Array:
    """The G2U rates (Mbit/s) of the last measured gains [Q, Z], 0 for padded GUs and UAVs: the
    observation's R and what the max-weight schedule weighs."""
    p_gu = physics.dbm_to_watt(params.gu_power_dbm)
    noise = physics.dbm_to_watt(params.noise_dbm)
    r = physics.rate_mbps(p_gu * physics.db_to_linear(state.g2u_db), noise, params.bandwidth_hz)
    return r * params.gu_mask[:, None] * params.uav_mask[None, :]


def served_age(since_served: jax.Array, collected: jax.Array, params: EnvParams) -> jax.Array:
    """Slots since each GU was last served [Q]: 0 where a LE-UAV collected from it this slot
    (collected [Q, Z] Mbit), one more than before elsewhere; 0 for padded GUs [I-25]."""
    served = jnp.sum(collected, axis=1) > 0.0
    return jnp.where(served, 0.0, since_served + 1.0) * params.gu_mask


def fly(uav_pos: jax.Array, dec: actions.Decoded, params: EnvParams) -> jax.Array:
    """The flying sub-slot (2): LE-UAV positions [Z, 2] after the requested steps; moves beyond
    t_f v_m are clipped to it (and penalised by r_v in (18)), positions stay inside the area."""
    max_step = params.v_max * params.t_fly
    norm = jnp.sqrt(jnp.sum(dec.step * dec.step, axis=-1, keepdims=True))
    step = dec.step * jnp.minimum(1.0, max_step / jnp.maximum(norm, 1e-9))
    return eavesdropper.clip_to_area(uav_pos + step, params)


def link_fading_normals(key: jax.Array, num_gus: int, num_uavs: int) -> tuple[jax.Array, jax.Array]:
    """The Rician NLoS normals of every G2U link, receiver-major: -> (real, imaginary) [Z + 1, Q].

    Rows 0..Z-1 are the LE-UAVs, row Z the EA-UAV. One pair per link (receiver, GU), a function
    of (key, receiver, GU) alone (``rng.pair_normals``; the EA-UAV is receiver label ``EA_ROW``),
    so the draws are prefix-consistent in both Q and Z: an env padded to more GUs or UAVs sees
    the same channels on its real links as the unpadded one [I-18].
    """
    rows = jnp.concatenate(
        [jnp.arange(num_uavs, dtype=jnp.uint32), jnp.full((1,), EA_ROW, jnp.uint32)]
    )
    return rng.pair_normals(key, rows, num_gus)


EA_ROW = 2**31  # the EA-UAV's row label in the fading draws: beyond any LE-UAV index


def bs_position(params: EnvParams) -> jax.Array:
    return jnp.stack([params.bs_x, params.bs_y])
