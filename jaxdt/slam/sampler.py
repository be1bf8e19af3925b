"""The real-environment sampler of Algorithm 1: the deployed policy acts in the real network,
its reports enter the fusion buffer (21)-(22) and the demand counts."""

from __future__ import annotations

import jax.numpy as jnp

from jaxdt import rollout
from jaxdt.envs import actions
from jaxdt.twin import buffer as fusion

METRICS = ("secure_throughput", "throughput", "eavesdropped", "reward")


def make_sampler(env, act: rollout.PolicyAct, slots: int, delta_min: float, window: int):
    """-> ``sample(key, actor_params, params, env_state, buf, counts, t0)`` for ONE run (vmap it
    over seeds) -> (env_state, buf, counts, metrics [slots] per ``METRICS``).

    Every LE-UAV reports what it measured each slot, eta(t) = {h(t), l_e(t)} (with the slot's
    modes, ``ChannelSample.jam``): each report is one real interaction (the paper's "each
    information collection"). counts: [2, Q] packets seen
    and slots observed per GU; served GUs report their arrivals (the demand posterior's data).
    params: the real env's EnvParams (traced: runs of different scenario data share the program).
    """

    def sample(key, actor_params, params, state, buf, counts, t0):
        def record(carry, before, step):
            buf, counts, t = carry
            _, new, out, extras, action, exo = step
            jam = actions.decode(action, params).jam  # who jammed: the leaders know their modes
            payload = fusion.ChannelSample.from_slot(
                new.g2u_db, out.collected, before.ea_pos, new.uav_pos, new.ea_pos, jam
            )
            buf = fusion.insert(buf, new.uav_pos, t, payload, delta_min, window)
            served = (jnp.sum(out.collected, axis=1) > 0).astype(jnp.float32)
            counts = counts + jnp.stack([served * exo.arrivals / params.packet_mbit, served])
            return (buf, counts, t + 1), {k: extras[k] for k in METRICS}

        state, (buf, counts, _), metrics = rollout.scan_slots(
            env, params, act, actor_params, state, key, slots, record, (buf, counts, t0)
        )
        return state, buf, counts, metrics

    return sample


__all__ = ["METRICS", "make_sampler"]
