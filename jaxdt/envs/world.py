"""The hidden "real world": GU positions, a shadowing field and drifting traffic hotspots.

None of it is in the agent's default observation; the digital twin has to learn it from samples.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxdt import physics, rng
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
    gu_pos = rng.uniform(k_gu, (q, 2)) * params.area_size
    freqs = rng.normal(k_w, (m, 2)) / params.shadow_corr_m
    coefs = rng.normal(k_c, (q, 2 * m)) * (params.shadow_std_db / jnp.sqrt(m))
    hotspots = rng.uniform(k_h, (2, h, 2)) * params.area_size
    return World(gu_pos, freqs, coefs, hotspots)


def fixed_world(cfg: ScenarioConfig, params: EnvParams) -> World:
    """The world of ``cfg.world_seed``, drawn once when the params are built (not per step)."""
    return sample_world(jax.random.PRNGKey(cfg.world_seed), cfg, params)


def world_for_episode(key: jax.Array, cfg: ScenarioConfig, params: EnvParams) -> World:
    """A fresh world drawn from ``key`` if ``params.randomize_world``, else ``params.world``.

    ``lax.cond`` skips the draw entirely when params are not batched (the common case); the
    auto-reset evaluates this every step, so that matters.
    """
    return jax.lax.cond(
        params.randomize_world, lambda: sample_world(key, cfg, params), lambda: params.world
    )


def hotspot_centres(world: World, time: jax.Array, params: EnvParams) -> jax.Array:
    """Centres at slot t, drifting A -> B -> A with period ``hotspot_period``. -> [H, 2]."""
    w = 0.5 * (1.0 - jnp.cos(2.0 * jnp.pi * time / params.hotspot_period))
    return (1.0 - w) * world.hotspots[0] + w * world.hotspots[1]


def arrival_rate(world: World, time: jax.Array, params: EnvParams) -> jax.Array:
    """lambda_q(t): mean packets per slot at each GU = base + peak * sum_h exp(-|k_q - c_h|^2/2r^2). -> [Q]."""
    c = hotspot_centres(world, time, params)
    d2 = physics.planar_squared_distance(c, world.gu_pos)  # [H, Q]: GUs minor, as in physics
    bump = jnp.sum(jnp.exp(-0.5 * d2 / params.hotspot_radius_m**2), axis=0)
    return params.base_rate + params.hotspot_rate * bump


def poisson_inverse_cdf(u: jax.Array, rate: jax.Array, max_count: int) -> jax.Array:
    """Poisson(rate) draws from uniforms u by inverting the CDF over 0 .. max_count-1.

    jax.random.poisson uses a rejection while-loop; under vmap every env waits for the slowest
    one, which made arrivals the most expensive part of a step. This is branch-free: a fixed-length
    recursion over the support (XLA's CPU cumsum is a quadratic reduce-window, so no cumsum). Exact up
    to the truncation P(N >= max_count), which ``max_arrivals`` keeps below 1e-12, and to float32
    rounding of the CDF (the draws equal scipy's ``poisson.ppf(u, rate)``, tests/test_env.py).

    Up to ``FULL_UNROLL`` terms (the default scenario: 43) the recursion is unrolled into one fused
    loop over the GUs, and the pmf runs as two interleaved chains, pmf(k) = pmf(k-2) rate^2 /
    (k (k-1)): the serial pmf(k-1) rate / k made each GU wait on a multiply and a divide per term.
    Both measured faster under vmap than a rolled loop and one chain (docs/PERFORMANCE.md).
    """

    def body(k, carry):
        pmf, cdf, count = carry
        pmf = pmf * rate / k  # pmf(k) = pmf(k-1) rate / k
        cdf = cdf + pmf
        return pmf, cdf, count + (cdf < u)

    pmf = jnp.exp(-rate)
    if max_count > FULL_UNROLL:
        return jax.lax.fori_loop(
            1, max_count, body, (pmf, pmf, (pmf < u).astype(jnp.float32)), unroll=8
        )[2]
    # static loops over the support, not over GUs or envs
    pmfs = [pmf, pmf * rate]
    rate2 = rate * rate
    for k in range(2, max_count):
        pmfs.append(pmfs[k - 2] * rate2 * (1.0 / (k * (k - 1))))
    cdf, count = jnp.zeros_like(pmf), jnp.zeros_like(pmf)
    for p in pmfs:
        cdf = cdf + p
        count = count + (cdf < u)
    return count


FULL_UNROLL = 128  # longest Poisson support unrolled in full (compile time grows with it)


def max_arrivals(cfg: ScenarioConfig) -> int:
    """A static bound on packets per slot: mean + 8 sd + 10 at the largest possible rate."""
    peak = cfg.base_rate + cfg.hotspot_rate * cfg.num_hotspots
    return int(peak + 8.0 * peak**0.5 + 10.0)


def sample_arrivals(
    key: jax.Array, rate: jax.Array, params: EnvParams, max_count: int
) -> jax.Array:
    """d_q in (12): Poisson(lambda_q) packets of ``packet_mbit`` each. -> [Q] Mbit."""
    u = jax.random.uniform(key, rate.shape)
    return poisson_inverse_cdf(u, rate, max_count) * params.packet_mbit


def g2u_shadowing(world: World, rx_pos: jax.Array) -> jax.Array:
    """Shadowing (dB) of every GU's link to receivers at rx_pos [R, 2]. -> [R, Q]."""
    return physics.shadowing_db(rx_pos, world.shadow_freqs, world.shadow_coefs)


def fading_free_gain_db(world: World, rx_pos: jax.Array, params: EnvParams) -> jax.Array:
    """The true G2U gain (dB) without small-scale fading, path loss + shadowing (3), of every GU
    at receivers rx_pos [R, 2]: what the UAVs measure at take-off and what the twin's channel
    map estimates. -> [R, Q]."""
    shadow = g2u_shadowing(world, rx_pos)
    _, gain_db = physics.g2u_gain(
        rx_pos,
        world.gu_pos,
        shadow,
        jnp.ones_like(shadow),
        params.altitude,
        params.ref_gain_db,
        params.alpha_g2u,
    )
    return gain_db
