"""One slot of the network: collection (4)-(7), forwarding (9)-(10), accounting (11)-(15).

``run_slot`` is THE network step. The real environment feeds it channels computed from the
hidden world; the digital twin feeds it channels predicted by its models. Both share this code.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxdt import physics
from jaxdt.config import EnvParams
from jaxdt.envs.actions import Decoded


@struct.dataclass
class Channels:
    """Power gains for one slot (linear). g2u [Z, Q] (receiver-major, see physics), g2e [Q],
    u2f [Z, F] (col 0 = BS), u2e [Z]."""

    g2u: jax.Array
    g2e: jax.Array
    u2f: jax.Array
    u2e: jax.Array


@struct.dataclass
class SlotOutcome:
    """Everything a slot produced (Mbit, Mbit/s). Shapes: Q GUs, Z UAVs, F = Z + 1."""

    rate_gu: jax.Array  # [Q, Z] R_{q,z} (4)
    rate_gu_e: jax.Array  # [Q] R_{q,e} (6)
    rate_uu: jax.Array  # [Z, F] S_{z,f} (9)
    rate_uu_e: jax.Array  # [Z] S_{z,e} (10)
    collected: jax.Array  # [Q, Z] Mbit from GU q into UAV z
    sent: jax.Array  # [Z] Mbit UAV z sent to its next hop
    relayed_in: jax.Array  # [Z] Mbit UAV z received from other UAVs
    leak_gu: jax.Array  # [Q] Mbit intercepted from GU q
    leak_uav: jax.Array  # [Z] Mbit intercepted from UAV z
    queue: jax.Array  # [Q] W_q(t+1) (12)
    buffer: jax.Array  # [Z] D_z(t+1) (13)
    dropped: jax.Array  # [Z] Mbit discarded at D_x
    throughput: jax.Array  # u(t) (14)
    eavesdropped: jax.Array  # E(t) (11)
    secure_throughput: jax.Array  # U(t) (15)


def link_gains(
    uav_pos, ea_pos, params: EnvParams, bs_pos
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """LoS gains that depend only on positions: u2f [Z, F], u2e [Z], (jamming uses u2e too).

    uav_pos [Z, 2], ea_pos [2], bs_pos [2]. UAV->BS uses the same LoS law with the BS mast height.
    """
    to_uav = physics.u2u_gain(uav_pos, uav_pos, 0.0, params.ref_gain_db, params.alpha_u2u)
    to_bs = physics.u2u_gain(
        uav_pos,
        bs_pos[None, :],
        params.altitude - params.bs_height,
        params.ref_gain_db,
        params.alpha_u2u,
    )
    u2f = jnp.concatenate([to_bs, to_uav], axis=1)
    u2e = physics.u2u_gain(uav_pos, ea_pos[None, :], 0.0, params.ref_gain_db, params.alpha_u2u)[
        :, 0
    ]
    return u2f, u2e


@struct.dataclass
class LeaderPlan:
    """The LE-UAVs' side of a slot, which does not depend on where the EA-UAV is.

    x [Z, Q] and phi [Z, F]: the links that carry data; rate_gu [Z, Q], rate_uu [Z, F]; collected
    [Z, Q]; after_collection [Z] D_z + collected; sent, relayed_in [Z]. G2U arrays are
    receiver-major (physics); SlotOutcome gives them in the paper's [Q, Z] order.
    """

    x: jax.Array
    phi: jax.Array
    rate_gu: jax.Array
    rate_uu: jax.Array
    collected: jax.Array
    after_collection: jax.Array
    sent: jax.Array
    relayed_in: jax.Array


def leader_side(queue, buffer, dec: Decoded, g2u, u2f, params: EnvParams) -> LeaderPlan:
    """Collection (4)-(5) then forwarding (9) of one slot. queue [Q], buffer [Z], g2u [Z, Q], u2f [Z, F].

    Nodes with nothing to send stay silent and cause no interference [I-4].
    """
    p_gu = physics.dbm_to_watt(params.gu_power_dbm)
    p_uav = physics.dbm_to_watt(params.uav_power_dbm)
    noise = physics.dbm_to_watt(params.noise_dbm)
    x = dec.x.T * (queue > 0)[None, :]  # [Z, Q]
    rate_gu = physics.gu_uav_rates(x, g2u, p_gu, noise, params.bandwidth_hz)
    collected = physics.gu_collection(queue, x, rate_gu, params.t_collect)
    after_collection = buffer + jnp.sum(collected, axis=1)
    phi = dec.phi * (after_collection > 0)[:, None]
    rate_uu = physics.u2u_rates(phi, u2f, p_uav, noise, params.bandwidth_hz)
    sent, relayed_in = physics.uav_forwarding(after_collection, phi, rate_uu, params.t_relay)
    return LeaderPlan(x, phi, rate_gu, rate_uu, collected, after_collection, sent, relayed_in)


def eavesdropper_side(plan: LeaderPlan, jam, g2e, u2e, params: EnvParams):
    """R_{q,e} (6)-(7), S_{z,e} (10) and the leaked Mbit [I-5] of a plan.

    g2e: [..., Q] (EA positions leading), u2e: [Z, ...] (EA positions trailing): each with its
    long axis minor. -> (R_e [..., Q], S_e [Z, ...], leak_gu [..., Q], leak_uav [Z, ...]).
    """
    p_gu = physics.dbm_to_watt(params.gu_power_dbm)
    p_uav = physics.dbm_to_watt(params.uav_power_dbm)
    p_jam = physics.dbm_to_watt(params.jamming_power_dbm)
    noise = physics.dbm_to_watt(params.noise_dbm)
    bw = params.bandwidth_hz
    jamming = physics.jamming_at_eavesdropper(jam, u2e, p_jam)
    rate_gu_e = physics.eavesdropper_gu_rates(plan.x, g2e, jamming, p_gu, noise, bw)
    rate_uu_e = physics.eavesdropper_u2u_rates(plan.phi, u2e, jamming, p_uav, noise, bw)
    leak_gu = physics.leaked(
        jnp.sum(plan.collected, axis=0), jnp.sum(plan.rate_gu, axis=0), rate_gu_e
    )
    tail = (1,) * (u2e.ndim - 1)
    link = jnp.sum(plan.rate_uu, axis=1)
    leak_uav = physics.leaked(
        plan.sent.reshape(plan.sent.shape + tail), link.reshape(link.shape + tail), rate_uu_e
    )
    return rate_gu_e, rate_uu_e, leak_gu, leak_uav


def run_slot(
    queue: jax.Array,
    buffer: jax.Array,
    dec: Decoded,
    ch: Channels,
    arrivals: jax.Array,
    params: EnvParams,
) -> SlotOutcome:
    """The slot after the flight: collect (t_c), forward (t_r), update queues and buffers.

    queue [Q] W_q(t); buffer [Z] D_z(t); arrivals [Q] d_q (Mbit).
    """
    plan = leader_side(queue, buffer, dec, ch.g2u, ch.u2f, params)
    rate_gu_e, rate_uu_e, leak_gu, leak_uav = eavesdropper_side(
        plan, dec.jam, ch.g2e, ch.u2e, params
    )
    # accounting: (11)-(15)
    new_buffer, dropped = physics.uav_buffer_update(
        plan.after_collection, plan.sent, plan.relayed_in, params.uav_buffer_mbit
    )
    new_queue = physics.gu_queue_update(queue, jnp.sum(plan.collected, axis=0), arrivals)
    u = physics.bs_throughput(plan.phi, plan.sent)
    e = physics.total_eavesdropped(leak_gu, leak_uav)
    return SlotOutcome(
        rate_gu=plan.rate_gu.T,  # the paper's [Q, Z]
        rate_gu_e=rate_gu_e,
        rate_uu=plan.rate_uu,
        rate_uu_e=rate_uu_e,
        collected=plan.collected.T,
        sent=plan.sent,
        relayed_in=plan.relayed_in,
        leak_gu=leak_gu,
        leak_uav=leak_uav,
        queue=new_queue,
        buffer=new_buffer,
        dropped=dropped,
        throughput=u,
        eavesdropped=e,
        secure_throughput=physics.secure_throughput(u, e, params.lam),
    )
