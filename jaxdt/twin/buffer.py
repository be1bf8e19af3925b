"""The fusion buffer M_t of real-environment samples: Section V-A, eqs. (21)-(22).

Each time the LE-UAVs act in the real network, every reporting LE-UAV-z adds a sample
eta(t) taken at its location l_z(t). Older samples within delta_min of l_z(t), the set
delta_z(M_{t-1}) of (21), are obsolete and are dropped before eta(t) is appended (22).

The buffer has a fixed capacity C and a validity mask, so every fill level shares one
compilation; it is a pytree, so a batch of buffers is a vmap away. Shapes: C slots,
Z reporting UAVs per call, Q ground users; the payload is any pytree of per-sample
arrays (``ChannelSample`` is the twin's default).

Semantics of ``insert(buffer, pos, time, payload, delta_min, window, report_mask)``:

1. Window H_t: every sample with ``time - sample.time >= window`` is evicted, so the
   buffer holds the ``window`` most recent slots (window >= 1). This happens even when
   no UAV reports: time has passed.
2. For z = 0, ..., Z-1 with ``report_mask[z]``, in that order:
   a. remove every stored sample with ||pos[z] - sample.pos|| <= delta_min, eq. (21);
   b. if the buffer is full, evict the oldest sample: smallest ``time``, ties broken by
      earliest insertion;
   c. append (pos[z], time, z, payload[z]), eq. (22).
   Step (a) also removes a sample of the *same* slot from an earlier UAV z' < z within
   delta_min: the paper assumes that nearby LE-UAVs have the same observations, so the
   later report replaces the earlier one instead of duplicating it.

Consequences (tested): no two valid samples are ever within delta_min of each other,
no valid sample is older than the window, and the newest report of each slot is
always stored.

Storage order is an implementation detail (a new sample takes the first free slot);
read the buffer through ``as_arrays`` and the validity mask. Invalid slots keep stale
values.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

_INT_MAX = jnp.iinfo(jnp.int32).max


@struct.dataclass
class FusionBuffer:
    """M_t as a fixed-capacity pytree.

    pos: [C, 2] float32 location of the reporting LE-UAV when the sample was taken;
    time: [C] int32 slot index of the sample; uav: [C] int32 index z of the reporter
    (-1 if never written); valid: [C] bool; order: [C] int32 insertion counter (breaks
    ties between samples of one slot when the oldest is evicted); next_order: [] int32;
    payload: pytree whose leaves are [C, ...] (per-sample data, e.g. ChannelSample).
    """

    pos: jax.Array
    time: jax.Array
    uav: jax.Array
    valid: jax.Array
    order: jax.Array
    next_order: jax.Array
    payload: Any

    @classmethod
    def empty(cls, capacity: int, example_payload: Any = None) -> FusionBuffer:
        """An empty buffer of ``capacity`` slots.

        example_payload: pytree of ONE sample's arrays (shapes without the leading axis),
        e.g. ``ChannelSample.example(Q, Z)``; its shapes and dtypes fix the payload's.
        None stores no payload.
        """
        payload = {} if example_payload is None else example_payload
        payload = jax.tree.map(
            lambda x: jnp.zeros((capacity, *jnp.shape(x)), jnp.asarray(x).dtype), payload
        )
        return cls(
            pos=jnp.zeros((capacity, 2), jnp.float32),
            time=jnp.zeros((capacity,), jnp.int32),
            uav=jnp.full((capacity,), -1, jnp.int32),
            valid=jnp.zeros((capacity,), bool),
            order=jnp.zeros((capacity,), jnp.int32),
            next_order=jnp.zeros((), jnp.int32),
            payload=payload,
        )

    @property
    def capacity(self) -> int:
        """C, the number of slots (static)."""
        return self.valid.shape[-1]


@struct.dataclass
class ChannelSample:
    """The twin's default payload: what one LE-UAV-z reports in slot t.

    gains_db: [Q] log channel gain |h_{q,z}|^2 in dB (3) of every GU at the UAV's
    location (the channel map's targets at X = pos); collected: [Q] Mbit collected from
    each GU by this UAV in the slot (the traffic posterior's data); ea_prev: [2] the
    EA-UAV's position at the end of slot t-1; uav_positions: [Z, 2] all LE-UAVs' positions
    in slot t; ea_pos: [2] the EA-UAV's position in slot t; jam: [Z] all LE-UAVs' jamming
    indicators psi in slot t (the leaders know their own modes; the mode-aware EA-motion
    model's extra inputs [I-23]).

    The EA-UAV, the Stackelberg follower (17), moves after the LE-UAVs, so
    (ea_prev, uav_positions) -> ea_pos is one complete transition of the EA-motion
    model, known at slot t: each sample is self-contained and survives fusion without
    a partner sample.
    """

    gains_db: jax.Array
    collected: jax.Array
    ea_prev: jax.Array
    uav_positions: jax.Array
    ea_pos: jax.Array
    jam: jax.Array

    @classmethod
    def example(cls, num_gus: int, num_uavs: int) -> ChannelSample:
        """Zeros of one sample's shapes, for ``FusionBuffer.empty``."""
        z = jnp.zeros
        return cls(z(num_gus), z(num_gus), z(2), z((num_uavs, 2)), z(2), z(num_uavs))

    @classmethod
    def from_slot(
        cls, gains_db, collected, ea_prev, uav_positions, ea_pos, jam=None
    ) -> ChannelSample:
        """The Z reports of one slot, from the environment's layout. -> leaves [Z, ...].

        gains_db: [Q, Z] (the env's g2u_db); collected: [Q, Z] (network.SlotOutcome);
        ea_prev: [2]; uav_positions: [Z, 2]; ea_pos: [2]; jam: [Z] the decoded modes
        (``actions.Decoded.jam``; None: nobody jams). The slot-wide fields are repeated for
        every reporter.
        """
        uav_positions = jnp.asarray(uav_positions, jnp.float32)
        num_uavs = uav_positions.shape[0]

        def rep(x):
            x = jnp.asarray(x, jnp.float32)
            return jnp.broadcast_to(x, (num_uavs, *x.shape))

        return cls(
            gains_db=jnp.asarray(gains_db, jnp.float32).T,
            collected=jnp.asarray(collected, jnp.float32).T,
            ea_prev=rep(ea_prev),
            uav_positions=rep(uav_positions),
            ea_pos=rep(ea_pos),
            jam=rep(jnp.zeros((num_uavs,)) if jam is None else jam),
        )


def _oldest(valid: jax.Array, time: jax.Array, order: jax.Array) -> jax.Array:
    """Slot of the oldest valid sample: smallest time, then earliest insertion. -> [] int32."""
    t_min = jnp.min(jnp.where(valid, time, _INT_MAX))
    tied = valid & (time == t_min)
    return jnp.argmin(jnp.where(tied, order, _INT_MAX)).astype(jnp.int32)


def _insert_one(buf: FusionBuffer, report) -> tuple[FusionBuffer, None]:
    """One UAV's report: (21) removal, full-buffer eviction, then the append of (22)."""
    pos, time, z, payload, active, delta2 = report
    d2 = jnp.sum((buf.pos - pos) ** 2, axis=-1)
    # delta_z(M_{t-1}) of (21); squared distances keep the boundary exact on a grid
    stale = buf.valid & (d2 <= delta2)
    valid = buf.valid & ~(stale & active)
    free = ~valid
    slot = jnp.where(
        jnp.any(free), jnp.argmax(free).astype(jnp.int32), _oldest(valid, buf.time, buf.order)
    )

    def put(column, value):
        return column.at[slot].set(jnp.where(active, value.astype(column.dtype), column[slot]))

    new = buf.replace(
        pos=put(buf.pos, pos),
        time=put(buf.time, time),
        uav=put(buf.uav, z),
        valid=valid.at[slot].set(valid[slot] | active),
        order=put(buf.order, buf.next_order),
        next_order=buf.next_order + active.astype(jnp.int32),
        payload=jax.tree.map(put, buf.payload, payload),
    )
    return new, None


def _insert(buffer, pos, time, payload=None, delta_min=0.0, window=_INT_MAX, report_mask=None):
    num = pos.shape[0]
    time = jnp.asarray(time, jnp.int32)
    payload = {} if payload is None else payload
    mask = jnp.ones((num,), bool) if report_mask is None else jnp.asarray(report_mask, bool)
    delta = jnp.asarray(delta_min, jnp.float32)
    # window H_t: keep the `window` most recent slots (before insertion, to free space)
    keep = (time - buffer.time) < jnp.asarray(window, jnp.int32)
    buffer = buffer.replace(valid=buffer.valid & keep)
    reports = (
        jnp.asarray(pos, jnp.float32),
        jnp.broadcast_to(time, (num,)),
        jnp.arange(num, dtype=jnp.int32),
        payload,
        mask,
        jnp.broadcast_to(delta * delta, (num,)),
    )
    # eq. (22) for every z in turn: a scan, since report z sees the removals of z' < z
    buffer, _ = jax.lax.scan(_insert_one, buffer, reports)
    return buffer


_insert_jit = jax.jit(_insert)


def insert(
    buffer: FusionBuffer,
    pos: jax.Array,
    time,
    payload: Any = None,
    delta_min=0.0,
    window=_INT_MAX,
    report_mask: jax.Array | None = None,
) -> FusionBuffer:
    """Fuse one slot's reports into M_{t-1}, eqs. (21)-(22). -> M_t.

    pos: [Z, 2] LE-UAV locations l_z(t); time: [] int slot index t; payload: pytree
    matching the buffer's with leaves [Z, ...] (report z is payload[z]); delta_min: []
    fusion radius (inclusive); window: [] int, the number of most recent slots kept
    (>= 1; default: no window); report_mask: [Z] bool, which UAVs report (default all).
    All arguments but the shapes are traced: one compilation for every fill level,
    radius and window; vmap over buffers (and any argument) for a batch.
    See the module docstring for the exact order of removal and eviction.
    """
    return _insert_jit(buffer, pos, time, payload, delta_min, window, report_mask)


def count(buffer: FusionBuffer) -> jax.Array:
    """|M_t|, the number of valid samples. -> [] int32."""
    return jnp.sum(buffer.valid, axis=-1, dtype=jnp.int32)


def as_arrays(buffer: FusionBuffer, target=None) -> tuple[jax.Array, Any, jax.Array]:
    """The GP's view of M_t: (X [C, 2] sample locations, Y, mask [C] bool).

    Y is ``target(buffer.payload)`` if given (e.g. ``lambda p: p.gains_db`` -> [C, Q]),
    else the whole payload. Invalid slots hold stale values: pass the mask to the GP.
    """
    y = buffer.payload if target is None else target(buffer.payload)
    return buffer.pos, y, buffer.valid


def one_per_slot(buffer: FusionBuffer) -> jax.Array:
    """[C] bool: valid samples, keeping only the lowest-z reporter of each slot.

    Slot-wide data (ChannelSample's EA transition) is repeated in every report of a
    slot; this mask keeps one copy per slot. O(C^2).
    """
    v = buffer.valid
    same = (buffer.time[:, None] == buffer.time[None, :]) & v[:, None] & v[None, :]
    # earlier in (uav, storage index) order: one survivor per slot even if z repeats
    idx = jnp.arange(buffer.capacity)
    before = (buffer.uav[None, :] < buffer.uav[:, None]) | (
        (buffer.uav[None, :] == buffer.uav[:, None]) & (idx[None, :] < idx[:, None])
    )
    return v & ~jnp.any(same & before, axis=-1)


def ea_arrays(buffer: FusionBuffer, modes: bool = False) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The EA-motion model's view of a ChannelSample buffer.

    -> (X [C, 2 + 2Z] = (ea_prev, uav_positions flattened), with ``modes`` [C, 2 + 3Z] =
    (..., jam), Y [C, 2] = ea_pos, mask [C] bool, one sample per slot).
    """
    p = buffer.payload
    parts = [p.ea_prev, p.uav_positions.reshape(*p.ea_prev.shape[:-1], -1)]
    x = jnp.concatenate(parts + ([p.jam] if modes else []), -1)
    return x, p.ea_pos, one_per_slot(buffer)


def oldest(buffer: FusionBuffer) -> jax.Array:
    """Slot index of the oldest valid sample (next to be evicted when full), -1 if empty."""
    slot = _oldest(buffer.valid, buffer.time, buffer.order)
    return jnp.where(jnp.any(buffer.valid), slot, -1)


def newest(buffer: FusionBuffer) -> jax.Array:
    """Slot index of the most recently inserted valid sample, -1 if empty."""
    slot = jnp.argmax(jnp.where(buffer.valid, buffer.order, -1)).astype(jnp.int32)
    return jnp.where(jnp.any(buffer.valid), slot, -1)
