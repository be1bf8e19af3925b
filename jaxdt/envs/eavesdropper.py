"""The EA-UAV (the Stackelberg follower): best response (17), scripted policies, a learned policy.

Every follower moves after the LE-UAVs have committed their slot action and respects the speed
limit (2b); the best response also keeps d_m from every LE-UAV (2a) whenever some reachable
candidate allows it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxdt import physics
from jaxdt.config import EnvParams, ScenarioConfig
from jaxdt.envs import network
from jaxdt.envs.actions import Decoded
from jaxdt.envs.world import World


def polar_offsets(rings: int, angles: int) -> jax.Array:
    """Stay + ``rings`` x ``angles`` points on rings of radius i/rings (unit disk). -> [1 + R*A, 2].

    Alternate rings are rotated by half a sector so the grid covers the disk evenly.
    """
    r = jnp.repeat(jnp.arange(1, rings + 1) / rings, angles)
    turn = jnp.tile(jnp.arange(angles), rings) + 0.5 * (jnp.repeat(jnp.arange(rings), angles) % 2)
    theta = 2.0 * jnp.pi * turn / angles
    ring = jnp.stack([r * jnp.cos(theta), r * jnp.sin(theta)], axis=-1)
    return jnp.concatenate([jnp.zeros((1, 2)), ring], axis=0)


def path_loss_gain(rx_pos: jax.Array, gu_pos: jax.Array, params: EnvParams) -> jax.Array:
    """omega_0 d^-alpha of every GU to receivers rx_pos [R, 2]: the G2U gain without shadowing
    and with E|h~|^2 = 1, the eavesdropper's model of the channels [I-12]. -> [R, Q]."""
    d2 = physics.squared_distance(rx_pos, gu_pos, params.altitude)
    return physics.large_scale_gain(d2, params.ref_gain_db, params.alpha_g2u)


def mean_channels(world: World, uav_pos, ea_pos, params: EnvParams, bs_pos) -> network.Channels:
    """The channels the EA-UAV expects before the transmissions happen: it knows where everyone
    is, not the hidden shadowing nor the coming fading [I-12]."""
    rx = jnp.concatenate([uav_pos, ea_pos[None, :]], axis=0)
    gain = path_loss_gain(rx, world.gu_pos, params)
    u2f, u2e = network.link_gains(uav_pos, ea_pos, params, bs_pos)
    return network.Channels(g2u=gain[:-1], g2e=gain[-1], u2f=u2f, u2e=u2e)


def expected_eavesdropping(
    candidates: jax.Array,
    world: World,
    uav_pos: jax.Array,
    plan: network.LeaderPlan,
    dec: Decoded,
    params: EnvParams,
) -> jax.Array:
    """E(t) (11) the EA-UAV expects at each candidate position, given the LE-UAVs' plan. -> [C].

    The LE-side quantities (what is sent, at which rate) do not depend on where the EA-UAV is,
    so they are computed once (``plan``); the candidates are a leading axis of the EA's own
    links, evaluated together as batched array ops (no per-candidate loop or vmap).
    """
    g2e = path_loss_gain(candidates, world.gu_pos, params)  # [C, Q]
    u2e = physics.u2u_gain(uav_pos, candidates, 0.0, params.ref_gain_db, params.alpha_u2u)  # [Z, C]
    _, _, leak_gu, leak_uav = network.eavesdropper_side(plan, dec.jam, g2e, u2e, params)
    return physics.total_eavesdropped(leak_gu, leak_uav)


def clip_to_area(pos: jax.Array, params: EnvParams) -> jax.Array:
    return jnp.clip(pos, 0.0, params.area_size)


def expected_plan(
    world: World, ea_pos, uav_pos, queue, buffer, dec: Decoded, params: EnvParams, bs_pos
):
    """The LE-UAVs' slot as the EA-UAV predicts it from mean channels [I-12]. -> LeaderPlan."""
    ch = mean_channels(world, uav_pos, ea_pos, params, bs_pos)
    return network.leader_side(queue, buffer, dec, ch.g2u, ch.u2f, params)


def safe_scores(
    candidates, world: World, uav_pos, plan: network.LeaderPlan, dec: Decoded, params: EnvParams
):
    """Expected E(t) at each candidate [C, 2], minus 1e9 per LE-UAV closer than d_m (2a). -> [C].

    So a candidate that breaks (2a) loses to any that keeps it, and unsafe ones still rank
    among themselves by how few LE-UAVs they crowd."""
    e = expected_eavesdropping(candidates, world, uav_pos, plan, dec, params)
    near = physics.planar_squared_distance(uav_pos, candidates) < params.d_min**2  # [Z, C]
    near = near & (params.uav_mask[:, None] > 0)  # padded UAVs: never
    return e - 1e9 * jnp.sum(near, axis=0)


def best_response(
    cfg: ScenarioConfig,
    world: World,
    ea_pos: jax.Array,
    uav_pos: jax.Array,
    queue: jax.Array,
    buffer: jax.Array,
    dec: Decoded,
    params: EnvParams,
    bs_pos: jax.Array,
) -> jax.Array:
    """argmax of the expected E(t) over reachable candidates (17), coarse then fine. -> [2].

    Candidates closer than d_m to a LE-UAV are dominated by any that are not (2a).
    ``benchmarks/best_response.py`` measures what each grid costs and how close it gets to a
    dense grid's optimum.
    """
    max_step = params.v_max * params.t_fly
    plan = expected_plan(world, ea_pos, uav_pos, queue, buffer, dec, params, bs_pos)

    def score(cands):
        return safe_scores(cands, world, uav_pos, plan, dec, params)

    coarse = clip_to_area(ea_pos + max_step * polar_offsets(cfg.ea_rings, cfg.ea_angles), params)
    s = score(coarse)
    best, best_s = coarse[jnp.argmax(s)], jnp.max(s)
    if cfg.ea_refine:
        fine = best + (0.5 * max_step / cfg.ea_rings) * polar_offsets(1, cfg.ea_angles)[1:]
        # stay reachable: project back onto the disk of radius t_f v_m around the start (2b)
        off = fine - ea_pos
        norm = jnp.sqrt(jnp.sum(off * off, axis=-1, keepdims=True))
        fine = clip_to_area(
            ea_pos + off * jnp.minimum(1.0, max_step / jnp.maximum(norm, 1e-9)), params
        )
        fs = score(fine)
        best = jnp.where(jnp.max(fs) > best_s, fine[jnp.argmax(fs)], best)
    return best


def limit_step(ea_pos: jax.Array, target: jax.Array, params: EnvParams) -> jax.Array:
    """Move towards ``target`` by at most t_f v_m (2b), staying inside the area."""
    off = target - ea_pos
    norm = jnp.sqrt(jnp.sum(off * off))
    max_step = params.v_max * params.t_fly
    return clip_to_area(ea_pos + off * jnp.minimum(1.0, max_step / jnp.maximum(norm, 1e-9)), params)


def follow_nearest(ea_pos, uav_pos, params: EnvParams) -> jax.Array:
    """Chase the nearest LE-UAV, stopping 2 d_m short of it."""
    d = uav_pos - ea_pos[None, :]
    dist = jnp.sqrt(jnp.sum(d * d, axis=-1))
    i = jnp.argmin(jnp.where(params.uav_mask > 0, dist, jnp.inf))  # padded UAVs are nobody to chase
    stand_off = 2.0 * params.d_min
    target = uav_pos[i] - d[i] * stand_off / jnp.maximum(dist[i], 1e-9)
    return limit_step(ea_pos, target, params)


def patrol(ea_pos, time, params: EnvParams) -> jax.Array:
    """Fly a circle of radius ``patrol_radius_m`` around the area's centre at full speed."""
    centre = 0.5 * params.area_size * jnp.ones(2)
    omega = params.v_max * params.t_fly / jnp.maximum(params.patrol_radius_m, 1.0)
    theta = omega * (time + 1.0)
    target = centre + params.patrol_radius_m * jnp.stack([jnp.cos(theta), jnp.sin(theta)])
    return limit_step(ea_pos, target, params)


def follower_observation(
    uav_pos, ea_pos, rate_gu_e, rate_uu_e, time, params: EnvParams
) -> jax.Array:
    """s^e(t): all UAVs' locations and the last eavesdropping rates R_e, S_e (Sec. IV-B). -> [2(Z+1)+Q+Z+1]."""
    pos = (
        jnp.concatenate([(uav_pos * params.uav_mask[:, None]).reshape(-1), ea_pos])
        / params.area_size
    )
    rates = (
        jnp.concatenate([rate_gu_e, rate_uu_e]) / params.rate_scale
    )  # padding: 0 (sends nothing)
    t = jnp.reshape(time / params.max_steps_in_episode, (1,)).astype(jnp.float32)
    return jnp.concatenate([pos, rates, t])


def learned(
    apply_fn, follower_params, obs, ea_pos, params: EnvParams
) -> tuple[jax.Array, jax.Array]:
    """A learned policy: ``apply_fn(follower_params, obs) -> move [2]`` (x t_f v_m per axis).

    -> (new position [2], speeding [] 0/1: the requested move exceeded t_f v_m, as r_v [I-8]).
    """
    move = jnp.clip(apply_fn(follower_params, obs), -1.0, 1.0)
    speeding = (jnp.sum(move * move) > 1.0 + 1e-6).astype(jnp.float32)
    return limit_step(ea_pos, ea_pos + move * params.v_max * params.t_fly, params), speeding
