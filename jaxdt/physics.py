"""The network step's equations (3)-(18), in the paper's order; one place, shared by real env and twin.

Every function is pure and works on one environment (vmap adds batch axes). Shapes use
Q = GUs, Z = LE-UAVs, F = Z + 1 nodes (index 0 = the BS, index f >= 1 = UAV f-1).
G2U arrays are receiver-major, [Z, Q] (or [R, Q] for R receivers): entry [z, q] is the paper's
x_{q,z}, R_{q,z}, |h_{q,z}|^2. With the GUs on the minor axis XLA's CPU backend vectorises the
per-link arithmetic and the sums over GUs; [Q, Z] (3 UAVs minor) wastes most of each SIMD
register and makes those sums strided (measured slower; docs/PERFORMANCE.md).
Units: metres, seconds, watts, Mbit, Mbit/s. Interpretations of the paper are in docs/MODEL.md
(cited here as [I-n]).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

# NumPy float32 scalars (the same float32 values jnp.log gives), not jax arrays: a jax array
# built at import time starts the XLA backend when the package is imported, before a user can
# set jax's config or call jax.distributed.initialize, and before a fork
LN10_OVER_10 = np.float32(math.log(10.0) / 10.0)
LN2 = np.float32(math.log(2.0))


def db_to_linear(x_db: jax.Array) -> jax.Array:
    return jnp.exp(x_db * LN10_OVER_10)


def dbm_to_watt(x_dbm: jax.Array) -> jax.Array:
    return jnp.exp((x_dbm - 30.0) * LN10_OVER_10)


def linear_to_db(x: jax.Array) -> jax.Array:
    return jnp.log(x) / LN10_OVER_10


# --- channels (Sec. III-C) ----------------------------------------------------------------


def planar_squared_distance(a: jax.Array, b: jax.Array) -> jax.Array:
    """|a_i - b_j|^2 in the plane. a: [A, 2], b: [B, 2] -> [A, B].

    Per coordinate rather than (a[:, None] - b[None]) reduced over a trailing axis of 2: XLA's
    CPU backend runs [A, B] planes far faster than a 4-D broadcast reduced over pairs under vmap
    (measured; docs/PERFORMANCE.md). The same floats, x^2 + y^2 either way.
    """
    dx = a[:, 0, None] - b[None, :, 0]
    dy = a[:, 1, None] - b[None, :, 1]
    return dx * dx + dy * dy


def squared_distance(a: jax.Array, b: jax.Array, dz: jax.Array) -> jax.Array:
    """|a_i - b_j|^2 in 3-D. a: [A, 2], b: [B, 2], dz: height difference. -> [A, B]."""
    # Floor at 1 m^2: the path-loss model holds in the far field only (a GU right under a UAV
    # is still 100 m away in 3-D, so this only guards degenerate altitudes).
    return jnp.maximum(planar_squared_distance(a, b) + dz * dz, 1.0)


def large_scale_gain_db(d2: jax.Array, ref_gain_db: jax.Array, alpha: jax.Array) -> jax.Array:
    """beta = omega_0 d^-alpha in dB (3), from the squared distance.

    Written as omega_0[dB] - 10 alpha/2 log10(d^2): XLA's CPU pow is much slower than log.
    """
    return ref_gain_db - 0.5 * alpha * linear_to_db(d2)


def large_scale_gain(d2: jax.Array, ref_gain_db: jax.Array, alpha: jax.Array) -> jax.Array:
    """beta = omega_0 d^-alpha (3), linear, from the squared distance: exp(ln omega_0 - alpha/2 ln d^2).

    The same law as ``large_scale_gain_db`` without the round trip through dB: one multiply-add
    between the log and the exp (measured faster for the best response's candidates;
    docs/PERFORMANCE.md).
    """
    return jnp.exp(ref_gain_db * LN10_OVER_10 - 0.5 * alpha * jnp.log(d2))


def rician_power(normals: jax.Array, k_db: jax.Array) -> jax.Array:
    """|h~|^2 of h~ = sqrt(K/(1+K)) h_LoS + sqrt(1/(1+K)) h_NLoS (3); E|h~|^2 = 1.

    normals: [..., 2] standard normal draws (real, imaginary part of the NLoS term; the LoS phase
    is irrelevant to |h~|^2 since CN(0,1) is circular). -> [...]
    """
    k = db_to_linear(k_db)
    los = jnp.sqrt(k / (1.0 + k))
    s = jnp.sqrt(0.5 / (1.0 + k))
    re = los + s * normals[..., 0]
    im = s * normals[..., 1]
    return re * re + im * im


def shadowing_db(rx_pos: jax.Array, freqs: jax.Array, coefs: jax.Array) -> jax.Array:
    """Log-normal shadowing S_q(l) [dB] of GU q's link to a receiver at l (random Fourier features).

    rx_pos: [R, 2] receiver positions; freqs: [M, 2] (rad/m); coefs: [Q, 2M] (dB). -> [R, Q].
    S_q(l) = sum_m a_qm cos(w_m.l) + b_qm sin(w_m.l): a Gaussian field whose covariance tends to
    std^2 exp(-|l-l'|^2 / (2 corr^2)) when w ~ N(0, corr^-2 I) and a, b ~ N(0, std^2 / M).
    """
    phase = rx_pos @ freqs.T  # [R, M]
    basis = jnp.concatenate([jnp.cos(phase), jnp.sin(phase)], axis=-1)  # [R, 2M]
    return basis @ coefs.T


def g2u_gain(
    rx_pos: jax.Array,
    gu_pos: jax.Array,
    shadow_db: jax.Array,
    fading: jax.Array,
    altitude: jax.Array,
    ref_gain_db: jax.Array,
    alpha: jax.Array,
) -> tuple[jax.Array, jax.Array]:
    """|h_{q,i}|^2 = beta_{q,i} 10^(S/10) |h~|^2 (3) for receivers i. -> (gain [R, Q], gain_db [R, Q]).

    rx_pos: [R, 2]; gu_pos: [Q, 2]; shadow_db, fading: [R, Q].
    """
    d2 = squared_distance(rx_pos, gu_pos, altitude)
    gain_db = (
        large_scale_gain_db(d2, ref_gain_db, alpha)
        + shadow_db
        + linear_to_db(jnp.maximum(fading, 1e-12))
    )
    return db_to_linear(gain_db), gain_db


def u2u_gain(
    tx_pos: jax.Array, rx_pos: jax.Array, dz: jax.Array, ref_gain_db: jax.Array, alpha: jax.Array
) -> jax.Array:
    """LoS air-to-air (and air-to-BS) power gain omega_0 d^-alpha. tx: [A, 2], rx: [B, 2] -> [A, B]."""
    return db_to_linear(
        large_scale_gain_db(squared_distance(tx_pos, rx_pos, dz), ref_gain_db, alpha)
    )


def rate_mbps(
    signal: jax.Array, noise_plus_interference: jax.Array, bandwidth_hz: jax.Array
) -> jax.Array:
    """B log2(1 + SINR) in Mbit/s; the paper's log(.) is read as Shannon's log2 [I-1]."""
    # log1p / ln 2 rather than log2(1 + .): XLA's CPU backend has no fused log2 (its YNN
    # fusions split it into a pass of its own), so log1p keeps the candidates' evaluation fused
    return (bandwidth_hz * 1e-6 / LN2) * jnp.log1p(signal / noise_plus_interference)


# --- collection sub-slot: (4)-(7) ---------------------------------------------------------------


def gu_uav_rates(
    x: jax.Array, gain: jax.Array, p_gu: jax.Array, noise: jax.Array, bandwidth_hz: jax.Array
) -> jax.Array:
    """R_{q,z} (4) with the co-channel GU interference I_{q,z} (5). -> [Z, Q] Mbit/s.

    x: [Z, Q] effective association (0/1; a GU with an empty queue is silent [I-4]);
    gain: [Z, Q] |h_{q,z}|^2. GUs served by the same UAV share its channel and interfere;
    different UAVs receive on orthogonal channels, as (5) sums over x_{p,z} of the same z [I-2].
    """
    rx = x * p_gu * gain  # [Z, Q] power of scheduled GUs at each UAV
    interference = jnp.sum(rx, axis=1, keepdims=True) - rx  # (5)
    return x * rate_mbps(p_gu * gain, noise + interference, bandwidth_hz)


def _same_channel(rx: jax.Array, channels: jax.Array) -> jax.Array:
    """sum_p rx_p [p on the same channel as q], i.e. (rx @ channels.T) @ channels. rx: [..., N];
    channels: [K, N], each column one-hot or zero (transmitter n on channel k). -> [..., N].

    Both products as broadcast-and-reduce with N (GUs) on the minor axis: under vmap a matmul
    is a batch of [C, 30] x [30, 3] products, which XLA's CPU dot runs one small matrix at a
    time (measured faster than a matmul or a gather for the second product; docs/PERFORMANCE.md)."""
    power = jnp.sum(rx[..., None, :] * channels, axis=-1)  # [..., K]
    return jnp.sum(power[..., :, None] * channels, axis=-2)


def jamming_at_eavesdropper(jam: jax.Array, gain_e: jax.Array, p_jam: jax.Array) -> jax.Array:
    """G_e = sum_j psi_j p_j |h_{j,e}|^2 (7), the jamming power at EA positions. -> [...] W.

    jam: [Z] psi; gain_e: [Z, ...] |h_{j,e}|^2 (LoS), trailing axes = EA positions. Jammers are
    broadband, so (7) and its U2U counterpart in (10) are the same sum; the j != z of (7) is
    automatic (a serving or sending UAV never jams, (1)).
    """
    return jnp.sum((jam * p_jam).reshape(jam.shape + (1,) * (gain_e.ndim - 1)) * gain_e, axis=0)


def eavesdropper_gu_rates(
    x: jax.Array,
    gain_e: jax.Array,
    jamming: jax.Array,
    p_gu: jax.Array,
    noise: jax.Array,
    bandwidth_hz: jax.Array,
) -> jax.Array:
    """R_{q,e} (6) with GU interference I_{q,e} and jamming G_{q,e} (7). -> [..., Q] Mbit/s.

    x: [Z, Q] (one-hot columns or zero, by (1)); gain_e: [..., Q] |h_{q,e}|^2; jamming: [...]
    ``jamming_at_eavesdropper``. Leading axes are EA positions (the best response evaluates many
    at once, as one batched array op, GUs on the minor axis).
    I_{q,e}: GUs on the same UAV channel as q, received at the EA-UAV (as (5), receiver e).
    """
    rx = p_gu * gain_e  # [..., Q]
    scheduled = jnp.sum(x, axis=0)  # [Q], 0/1 by (1)
    # power on each UAV's channel, back onto its GUs, minus the GU's own signal
    interference = _same_channel(rx, x) - rx * scheduled
    return scheduled * rate_mbps(rx, noise + interference + jamming[..., None], bandwidth_hz)


# --- forwarding sub-slot: (9)-(10) -----------------------------------------------------------------


def u2u_rates(
    phi: jax.Array, gain: jax.Array, p_uav: jax.Array, noise: jax.Array, bandwidth_hz: jax.Array
) -> jax.Array:
    """S_{z,f} (9), interference I_{z,f} from other UAVs sending to the same receiver f. -> [Z, F].

    phi: [Z, F] effective next hops (column 0 = BS); gain: [Z, F] |h_{z,f}|^2.
    """
    rx = phi * p_uav * gain
    interference = jnp.sum(rx, axis=0, keepdims=True) - rx
    return phi * rate_mbps(p_uav * gain, noise + interference, bandwidth_hz)


def eavesdropper_u2u_rates(
    phi: jax.Array,
    gain_e: jax.Array,
    jamming: jax.Array,
    p_uav: jax.Array,
    noise: jax.Array,
    bandwidth_hz: jax.Array,
) -> jax.Array:
    """S_{z,e} (10): I_{z,e} from UAVs on the same receiver's channel, G_{z,e} as (7). -> [Z, ...].

    phi: [Z, F] (one-hot rows or zero, by (1)); gain_e: [Z, ...] |h_{z,e}|^2 (LoS); jamming: [...]
    ``jamming_at_eavesdropper``. Trailing axes are EA positions: with the 3 UAVs leading, the
    best response's candidates are the minor (vectorised) axis ([C, Z] puts the 3 UAVs there).
    """
    tail = (1,) * (gain_e.ndim - 1)
    rx = p_uav * gain_e  # [Z, ...]
    sending = jnp.sum(phi, axis=1).reshape(phi.shape[:1] + tail)  # [Z, 1...]
    links = phi.reshape(phi.shape + tail)  # [Z, F, 1...]
    power = jnp.sum(links * rx[:, None], axis=0)  # [F, ...] power arriving for each receiver f
    interference = jnp.sum(links * power[None], axis=1) - rx * sending  # (10): same f, not z
    return sending * rate_mbps(rx, noise + interference + jamming[None], bandwidth_hz)


def leaked(sent: jax.Array, link_rate: jax.Array, eve_rate: jax.Array) -> jax.Array:
    """Mbit intercepted while `sent` Mbit crossed a link of rate `link_rate`: tau * min(R_e, R).

    The transmission lasts tau = sent / R; the eavesdropper learns R_e bits/s of it, never more
    than was sent [I-5]. Used for both terms of (11). sent, link_rate broadcast against eve_rate
    (extra axes = EA positions): tau is computed once per link, not per EA position.
    """
    tau = jnp.where(link_rate > 0, sent / jnp.where(link_rate > 0, link_rate, 1.0), 0.0)
    return jnp.minimum(eve_rate * tau, sent)


def total_eavesdropped(leak_gu: jax.Array, leak_uav: jax.Array) -> jax.Array:
    """E(t) (11) = sum_q t_c R_{q,e} + sum_z t_r S_{z,e}, in bits actually intercepted [I-5, I-6].

    leak_gu: [..., Q], leak_uav: [Z, ...] (EA positions leading and trailing, as the rates) -> [...]."""
    return jnp.sum(leak_gu, axis=-1) + jnp.sum(leak_uav, axis=0)


# --- queues and buffers: (12)-(13) -----------------------------------------------------------------


def gu_collection(queue: jax.Array, x: jax.Array, rates: jax.Array, t_c: jax.Array) -> jax.Array:
    """Mbit each GU delivers to each UAV: min(W_q, t_c R_{q,z}). queue [Q], x/rates [Z, Q] -> [Z, Q]."""
    return x * jnp.minimum(queue[None, :], t_c * rates)


def gu_queue_update(queue: jax.Array, collected_q: jax.Array, arrivals: jax.Array) -> jax.Array:
    """W_q(t+1) = [W_q(t) - sum_z t_c R_{q,z}]^+ + d_q (12); collected_q <= W_q already. -> [Q]."""
    return jnp.maximum(queue - collected_q, 0.0) + arrivals


def uav_forwarding(
    buffer_after_collection: jax.Array, phi: jax.Array, s_rates: jax.Array, t_r: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Mbit each UAV sends: min(D_z + collected, t_r S_{z,f}). -> (sent [Z], relayed_in [Z]).

    Data collected in this slot's t_c can leave in its t_r; data relayed in arrives at the end
    of t_r and is forwarded from the next slot on [I-3].
    """
    capacity = t_r * jnp.sum(phi * s_rates, axis=1)  # [Z]
    sent = jnp.minimum(buffer_after_collection, capacity)
    relayed_in = jnp.sum(phi[:, 1:] * sent[:, None], axis=0)  # [Z] column f>=1 is UAV f-1
    return sent, relayed_in


def uav_buffer_update(
    buffer_after_collection: jax.Array, sent: jax.Array, relayed_in: jax.Array, capacity: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """D_z(t+1) (13), outflow to any node of F (the BS included [I-3]), capped at D_x.

    -> (new buffer [Z], dropped [Z]): what exceeds D_x is discarded, and counted.
    """
    raw = jnp.maximum(buffer_after_collection - sent, 0.0) + relayed_in
    new = jnp.minimum(raw, capacity)
    return new, raw - new


def bs_throughput(phi: jax.Array, sent: jax.Array) -> jax.Array:
    """u(t) (14) = sum_z t_r S_{z,0}: the Mbit that reached the BS (column 0 of phi)."""
    return jnp.sum(phi[:, 0] * sent)


def secure_throughput(u: jax.Array, eavesdropped: jax.Array, lam: jax.Array) -> jax.Array:
    """U(t) = u(t) - lambda E(t) (15)."""
    return u - lam * eavesdropped


# --- penalties and reward: (18) ------------------------------------------------------------------


def collision_penalty(pos: jax.Array, d_min: jax.Array, mask: jax.Array | None = None) -> jax.Array:
    """r_f: number of LE-UAV pairs {z, z'} closer than d_min (unordered pairs) [I-7]. pos [Z, 2];
    mask [Z] (1 = exists): pairs with a padded UAV never count [I-18]."""
    close = planar_squared_distance(pos, pos) < d_min * d_min
    if mask is not None:
        close = close & (mask[:, None] > 0) & (mask[None, :] > 0)
    upper = jnp.triu(jnp.ones(close.shape, bool), k=1)
    return jnp.sum(close & upper).astype(jnp.float32)


def speed_penalty(requested_step: jax.Array, max_step: jax.Array) -> jax.Array:
    """r_v: number of LE-UAVs whose requested move exceeds t_f v_m [I-8]. requested_step [Z, 2]."""
    norm2 = jnp.sum(requested_step * requested_step, axis=-1)
    return jnp.sum(norm2 > (max_step * max_step) * (1.0 + 1e-6)).astype(jnp.float32)


def leader_reward(u_secure: jax.Array, r_f: jax.Array, r_v: jax.Array, mu1, mu2) -> jax.Array:
    """r_c(t) = U(t) - mu1 r_f(t) - mu2 r_v(t) (18)."""
    return u_secure - mu1 * r_f - mu2 * r_v


def follower_reward(eavesdropped: jax.Array, penalty_e: jax.Array, mu_e) -> jax.Array:
    """The EA-UAV's reward (19): E(t) - mu_e p_e(t), p_e being the safety term (20) [I-9]."""
    return eavesdropped - mu_e * penalty_e


def follower_penalty(ea_pos, uav_pos, speeding, d_min, mu1, mu2, mask=None) -> jax.Array:
    """p_e(t) (20): mu1 * #LE-UAVs within d_min of the EA-UAV + mu2 * [EA step > t_f v_m].

    ``speeding`` [] 0/1 is judged on the *requested* step (as r_v), never on float32 position
    differences, whose rounding at km coordinates exceeds any sensible tolerance.
    """
    d = uav_pos - ea_pos[None, :]
    near = jnp.sum(d * d, axis=-1) < d_min * d_min  # [Z]
    close = jnp.sum(
        near if mask is None else near & (mask > 0)
    )  # mask [Z]: padded UAVs never count
    return mu1 * close + mu2 * speeding
