"""The hidden "real world": GU positions, a shadowing field and drifting traffic hotspots.

None of it is in the agent's default observation; the digital twin has to learn it from samples.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxdt import physics
from jaxdt.config import EnvParams, ScenarioConfig


@struct.dataclass
class World:
    """One realisation of the hidden world.

    gu_pos: [Q, 2] ground-user positions (m).
    shadow_freqs: [M, 2] random Fourier frequencies (rad/m) of the shadowing field.
    shadow_coefs: [Q, 2M] per-GU coefficients (dB) of that field.
    hotspots: [2, H, 2] traffic hotspot centres at the two ends of their drift (A, B).
    """

    gu_pos: jax.Array
    shadow_freqs: jax.Array
    shadow_coefs: jax.Array
    hotspots: jax.Array


def sample_world(key: jax.Array, cfg: ScenarioConfig, params: EnvParams) -> World:
    """Draw a world: GUs uniform in the area, shadowing ~ GP(0, std^2 exp(-r^2/2corr^2)) [I-10]."""
    k_gu, k_w, k_c, k_h = jax.random.split(key, 4)
    q, m, h = cfg.num_gus, cfg.shadow_features, cfg.num_hotspots
    gu_pos = jax.random.uniform(k_gu, (q, 2)) * params.area_size
    freqs = jax.random.normal(k_w, (m, 2)) / params.shadow_corr_m
    coefs = jax.random.normal(k_c, (q, 2 * m)) * (params.shadow_std_db / jnp.sqrt(m))
    hotspots = jax.random.uniform(k_h, (2, h, 2)) * params.area_size
    return World(gu_pos, freqs, coefs, hotspots)


def world_for_episode(key: jax.Array, cfg: ScenarioConfig, params: EnvParams) -> World:
    """The per-episode world drawn from ``key``, or the fixed one of ``params.world_seed``."""
    fixed = sample_world(jax.random.PRNGKey(params.world_seed), cfg, params)
    fresh = sample_world(key, cfg, params)
    return jax.tree.map(lambda a, b: jnp.where(params.randomize_world, a, b), fresh, fixed)


def hotspot_centres(world: World, time: jax.Array, params: EnvParams) -> jax.Array:
    """Centres at slot t, drifting A -> B -> A with period ``hotspot_period``. -> [H, 2]."""
    w = 0.5 * (1.0 - jnp.cos(2.0 * jnp.pi * time / params.hotspot_period))
    return (1.0 - w) * world.hotspots[0] + w * world.hotspots[1]


def arrival_rate(world: World, time: jax.Array, params: EnvParams) -> jax.Array:
    """lambda_q(t): mean packets per slot at each GU = base + peak * sum_h exp(-|k_q - c_h|^2/2r^2). -> [Q]."""
    c = hotspot_centres(world, time, params)
    d2 = jnp.sum((world.gu_pos[:, None, :] - c[None, :, :]) ** 2, axis=-1)
    bump = jnp.sum(jnp.exp(-0.5 * d2 / params.hotspot_radius_m**2), axis=-1)
    return params.base_rate + params.hotspot_rate * bump


def sample_arrivals(key: jax.Array, rate: jax.Array, params: EnvParams) -> jax.Array:
    """d_q in (12): Poisson(lambda_q) packets of ``packet_mbit`` each. -> [Q] Mbit."""
    return jax.random.poisson(key, rate).astype(jnp.float32) * params.packet_mbit


def g2u_shadowing(world: World, rx_pos: jax.Array) -> jax.Array:
    """Shadowing (dB) of every GU's link to receivers at rx_pos [R, 2]. -> [Q, R]."""
    return physics.shadowing_db(rx_pos, world.shadow_freqs, world.shadow_coefs)
