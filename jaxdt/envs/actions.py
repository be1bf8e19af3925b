"""The hybrid action space and its decoding, which guarantees constraints (1)-(3) by construction.

An action is a dict:
  move:     [Z, 2] float in [-1, 1]: displacement / (v_m t_f) per axis (the diagonal can exceed
            the speed limit: that is clipped and penalised by r_v, as in the paper)
  mode:     [Z] int in {0, 1}: 1 = jamming (psi_z)
  next_hop: [Z] int in 0 .. Z-1: 0 = the BS, k >= 1 = the k-th other UAV (UAVs other than z,
            in index order), i.e. a node of F \\ {z}
  assoc:    [Q] int in 0 .. Z: 0 = idle, k >= 1 = UAV k-1 (``association="per_gu"``, default)
  schedule: [Z] int in 0 .. Q: 0 = idle, k >= 1 = GU k-1 (``association="schedule"``, in place
            of ``assoc``): each UAV serves at most one GU per slot, Sigma_q x_{q,z} <= 1, the
            literal reading of (3). A categorical per UAV can put all its mass on one GU, so a
            deterministic schedule is one of its policies [I-24]
  (neither): ``association="max_weight"``: the action has no association; the env schedules
            each slot itself (``max_weight_schedule``) and decodes it as a schedule [I-26]

Which of ``assoc`` / ``schedule`` an action holds is its structure (a pytree key), so ``decode``
needs no flag.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxdt import spaces
from jaxdt.config import EnvParams, ScenarioConfig

MODE_SWITCHING, FIXED_JAMMING, NO_JAMMING = 0, 1, 2


@struct.dataclass
class Decoded:
    """A decoded slot action. jam [Z] psi; x [Q, Z] associations; phi [Z, F] next hops (col 0 = BS)."""

    step: jax.Array  # [Z, 2] displacement requested (m)
    jam: jax.Array  # [Z] float 0/1
    x: jax.Array  # [Q, Z] float 0/1
    phi: jax.Array  # [Z, F] float 0/1


def action_space(cfg: ScenarioConfig) -> spaces.Dict:
    z, q = cfg.num_uavs, cfg.num_gus
    if cfg.association == "schedule":
        association = {"schedule": spaces.MultiDiscrete([q + 1] * z)}
    elif cfg.association == "max_weight":
        association = {}
    else:
        association = {"assoc": spaces.MultiDiscrete([z + 1] * q)}
    return spaces.Dict(
        {
            "move": spaces.Box(-1.0, 1.0, (z, 2)),
            "mode": spaces.MultiDiscrete([2] * z),
            "next_hop": spaces.MultiDiscrete([z] * z),  # |F \ {z}| = Z
            **association,
        }
    )


def other_uav_table(num_uavs: int) -> jax.Array:
    """[Z, Z] F-index of the node that next_hop k selects for UAV z (k = 0 -> BS = 0)."""
    z = jnp.arange(num_uavs)
    k = jnp.arange(num_uavs)
    # k-th other UAV (1-based k) skips z itself: UAV index k-1 if k-1 < z else k.
    uav = jnp.where(k[None, :] - 1 < z[:, None], k[None, :] - 1, k[None, :])
    return jnp.where(k[None, :] == 0, 0, uav + 1)


def jamming_modes(mode: jax.Array, params: EnvParams) -> jax.Array:
    """psi under the scheme: free (mode-switching), one fixed jammer, or none. -> [Z] float."""
    z = jnp.arange(mode.shape[0])
    fixed = (z == params.fixed_jammer).astype(jnp.float32)
    free = (mode > 0).astype(jnp.float32)
    return jnp.where(
        params.jam_scheme == NO_JAMMING,
        jnp.zeros_like(free),
        jnp.where(params.jam_scheme == FIXED_JAMMING, fixed, free),
    )


def _scheduled(schedule: jax.Array, serving: jax.Array, num_gus: int) -> jax.Array:
    """schedule [Z] (0 = idle, k >= 1 = GU k-1), serving [Z] 0/1 -> x [Q, Z] 0/1 with at most
    one UAV per GU (1): where several serving UAVs pick the same GU, the lowest-indexed one
    serves it and the others idle; a jamming or padded UAV's pick takes nothing [I-24]. (A UAV
    that then idles is not reassigned: the policy chose a GU, not a rank.)"""
    gu = jnp.clip(schedule, 0, num_gus)
    picked = (jnp.arange(1, num_gus + 1)[:, None] == gu[None, :]).astype(jnp.float32)
    picked = picked * serving[None, :]  # [Q, Z]
    earlier = jnp.cumsum(picked, axis=1) - picked  # UAVs before z that picked the same GU
    return picked * (earlier == 0)


AGE_FLOOR = 1e-3  # orders GUs served in the last slot (age 0) by rate, below every waiting GU


def max_weight_schedule(rate: jax.Array, age: jax.Array, serving: jax.Array) -> jax.Array:
    """rate [Q, Z] (G2U rates, 0 for padded GUs and UAVs; any positive scale), age [Q] (slots
    since served / T), serving [Z] 0/1 -> schedule [Z] int (0 idle, k = GU k-1) [I-26].

    Greedy max-weight matching: Z times, the (GU, serving UAV) pair of largest weight
    (age + AGE_FLOOR) * rate among the GUs and UAVs not yet matched is matched; a UAV whose best
    weight is 0 (no reachable GU) idles. The data waiting at a GU grows with its age, so this is
    the classic queue-times-rate scheduler on what the UAVs know. Z is a handful: a scan."""
    q_count, z_count = rate.shape
    w = (age[:, None] + AGE_FLOOR) * rate * serving[None, :]

    def pick(carry, _):
        w, schedule = carry
        q, z = jnp.unravel_index(jnp.argmax(w), w.shape)
        ok = w[q, z] > 0.0
        schedule = jnp.where(ok, schedule.at[z].set(q + 1), schedule)
        taken = (jnp.arange(q_count)[:, None] == q) | (jnp.arange(z_count)[None, :] == z)
        return (jnp.where(ok & taken, 0.0, w), schedule), None

    (_, schedule), _ = jax.lax.scan(
        pick, (w, jnp.zeros((z_count,), jnp.int32)), None, length=z_count
    )
    return schedule


def serving_uavs(mode: jax.Array, params: EnvParams) -> jax.Array:
    """[Z] 1 for the existing LE-UAVs that collect this slot (not jamming under the scheme)."""
    jam = jamming_modes(mode, params) * params.uav_mask
    return (1.0 - jam) * params.uav_mask


def decode(action: dict, params: EnvParams) -> Decoded:
    """Map any action of the space to one that satisfies (1)-(3).

    - a jamming UAV collects nothing, forwards nothing and receives no relayed data (3);
    - each GU has at most one UAV (1), by the per-GU categorical encoding, or under the per-UAV
      schedule by serving a GU picked twice from the lowest-indexed UAV [I-24];
    - each UAV has at most one next hop (1); a next hop that is jamming is replaced by the BS,
      which is always a valid receiver [I-11];
    - a padded UAV (``params.uav_mask`` 0) neither moves, jams, collects nor forwards, and a
      next hop that is padding is replaced by the BS, as a jamming one [I-18];
    - an action with no association (``association="max_weight"`` outside the env) associates
      nobody [I-26].
    """
    move = jnp.clip(action["move"], -1.0, 1.0)
    z_count = move.shape[0]
    active = params.uav_mask
    jam = jamming_modes(action["mode"], params) * active
    serving = serving_uavs(action["mode"], params)
    # associations (1), (3)
    if "schedule" in action:
        x = _scheduled(action["schedule"], serving, params.gu_mask.shape[0])
    elif "assoc" not in action:
        # association="max_weight" before the env schedules it (``SecureUAV.transition`` adds
        # the schedule first): callers outside the env read jam, phi and step, not x [I-26]
        x = jnp.zeros((params.gu_mask.shape[0], z_count))
    else:
        assoc = jnp.clip(action["assoc"], 0, z_count)
        x = (assoc[:, None] == jnp.arange(1, z_count + 1)[None, :]).astype(jnp.float32)
        x = x * serving[None, :]
    # next hops (1), (3)
    table = other_uav_table(z_count)
    hop = jnp.clip(action["next_hop"], 0, z_count - 1)
    target = jnp.take_along_axis(table, hop[:, None], axis=1)[:, 0]  # [Z] F-index
    target_busy = jnp.where(
        target > 0, 1.0 - serving[jnp.maximum(target - 1, 0)], 0.0
    )  # jamming or padding
    target = jnp.where(target_busy > 0, 0, target)
    phi = (target[:, None] == jnp.arange(z_count + 1)[None, :]).astype(jnp.float32) * serving[
        :, None
    ]
    step = move * (params.v_max * params.t_fly) * active[:, None]
    return Decoded(step=step, jam=jam, x=x, phi=phi)


def action_mask(params: EnvParams, association: str = "per_gu") -> dict:
    """Masks of the categorical heads that rule out choices padding makes meaningless [I-18]:
    a padded GU's association and a padded UAV's mode and next hop are fixed to 0, and nobody
    associates with or forwards to a padded UAV (nor schedules a padded GU). All True without
    padding. ``association``: the scenario's (``ScenarioConfig.association``).

    -> {"mode": [Z, 2], "next_hop": [Z, Z], "assoc": [Q, Z + 1] | "schedule": [Z, Q + 1]} bool
    (``jaxdt.rl.distributions``).
    """
    uav = params.uav_mask > 0
    gu = params.gu_mask > 0
    z_count = uav.shape[0]
    first = jnp.arange(z_count + 1) == 0  # [Z+1]: the "0" choice (idle / BS / no jamming)
    mode = jnp.where(uav[:, None], True, first[None, :2])
    # next_hop k of UAV z selects F-index table[z, k]; allowed if the BS or an existing UAV
    table = other_uav_table(z_count)
    exists = jnp.concatenate([jnp.ones((1,), bool), uav])  # [F]
    next_hop = jnp.where(uav[:, None], exists[table], first[None, :z_count])
    if association == "max_weight":  # no association head: the env schedules [I-26]
        return {"mode": mode, "next_hop": next_hop}
    if association == "schedule":
        scheduled = jnp.concatenate([jnp.ones((1,), bool), gu])  # [Q+1]: idle or a real GU
        first_gu = jnp.arange(gu.shape[0] + 1) == 0
        schedule = jnp.where(uav[:, None], scheduled[None, :], first_gu[None, :])
        return {"mode": mode, "next_hop": next_hop, "schedule": schedule}
    assoc = jnp.where(gu[:, None], exists[None, :], first[None, :])
    return {"mode": mode, "next_hop": next_hop, "assoc": assoc}
