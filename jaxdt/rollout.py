"""A deployed policy acting in an environment: policy -> action, one slot, and the slot scan.

Shared by the DT-SLAM sampler (``jaxdt.slam.sampler``), the sweeps' deployments, the figures'
traces and the Stackelberg game: "policy -> action" and "deploy for T slots" are written once,
here. Nothing here knows about learners or twins; it takes a flax actor and a distribution head.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np


@dataclass(frozen=True)
class PolicyAct:
    """``act(actor_params, obs, key, mask=None) -> env action``: an actor, sampled or at its mode.

    actor: a flax module whose ``apply(params, obs, mask)`` returns a distribution over the raw
    action; head: its distribution head (``to_action`` maps a raw draw to the env's action).
    Hashable by value, so callers built from equal configurations share compiled code.
    """

    actor: Any
    head: Any
    deterministic: bool = False

    def __call__(self, actor_params, obs, key, mask=None):
        dist = self.actor.apply(actor_params, obs, mask)
        raw = dist.mode() if self.deterministic else dist.sample(seed=key)
        return self.head.to_action(raw)

    def greedy(self) -> PolicyAct:
        return PolicyAct(self.actor, self.head, True)

    def sampled(self) -> PolicyAct:
        return PolicyAct(self.actor, self.head, False)


def real_slot(env, params, act: Callable, actor_params, state, key):
    """One slot of a deployed policy in a running env: act, step, start a new episode after T.

    -> (state for the next slot, state after the step (before any reset), SlotOutcome, extras,
    action, Exogenous): the sampler needs what the UAVs measured (the pre-reset state and the
    outcome), the figures need the decoded action.
    """
    k_act, k_exo, k_reset = jax.random.split(key, 3)
    action = act(actor_params, env.get_obs(state, params), k_act)
    exo = env.sample_exogenous(k_exo, state, params)
    new, out, extras = env.transition(state, action, exo, params)
    _, fresh = env.reset_env(k_reset, params)
    done = new.time >= params.max_steps_in_episode
    after = jax.tree.map(lambda a, b: jnp.where(done, a, b), fresh, new)
    return after, new, out, extras, action, exo


def scan_slots(
    env, params, act: Callable, actor_params, state, key, slots: int, record, carry=None
):
    """Deploy for ``slots`` slots (a ``lax.scan`` of ``real_slot``; traceable, vmappable).

    record(carry, state_before, (after, new, out, extras, action, exo)) -> (carry, per-slot
    pytree): what the caller keeps of each slot (the sampler fills its fusion buffer in
    ``carry``; the figures record trajectories). -> (final env state, carry, records [slots, ...]).
    """

    def slot(c, k):
        s, inner = c
        step = real_slot(env, params, act, actor_params, s, k)
        inner, rec = record(inner, s, step)
        return (step[0], inner), rec

    (state, carry), records = jax.lax.scan(slot, (state, carry), jax.random.split(key, slots))
    return state, carry, records


def trace_record(params):
    """``record`` for ``scan_slots`` keeping what the figures draw, per slot: uav_pos [Z, 2],
    ea_pos [2], jam [Z], next_hop [Z] (0 = base station, k >= 1 = LE-UAV k-1, -1 = none),
    sent [Z], per_uav_to_bs [Z], collected_per_uav [Z], throughput, eavesdropped,
    secure_throughput, reward."""
    from jaxdt.envs import actions

    def record(carry, _, step):
        _, new, out, extras, action, _ = step
        dec = actions.decode(action, params)
        rec = {
            "uav_pos": new.uav_pos,
            "ea_pos": new.ea_pos,
            "jam": dec.jam,
            "next_hop": jnp.argmax(dec.phi, axis=1) - (jnp.sum(dec.phi, axis=1) == 0),
            "sent": out.sent,
            "per_uav_to_bs": out.sent * dec.phi[:, 0],
            "collected_per_uav": jnp.sum(out.collected, axis=0),
            **{k: extras[k] for k in ("throughput", "eavesdropped", "secure_throughput", "reward")},
        }
        return carry, rec

    return record


def _trace_run(env, act: Callable, slots: int):
    """-> run(params, actor_params, key) -> traces [slots, ...] from a fresh reset."""

    def run(params, actor_params, key):
        _, state = env.reset(key, params)
        _, _, traces = scan_slots(
            env,
            params,
            act,
            actor_params,
            state,
            jax.random.fold_in(key, 1),
            slots,
            trace_record(params),
        )
        return traces

    return run


@functools.lru_cache(maxsize=32)
def _traced(env, act: Callable, slots: int, batched: bool):
    """The jitted trace program of (env, act, slots), once per process: envs and acts are
    hashable by value (``SecureUAV``'s config, ``PolicyAct``), so callers that rebuild equal
    ones per run (``experiments.metrics.twin_fidelity``, once per seed) share one compile."""
    run = _trace_run(env, act, slots)
    return jax.jit(jax.vmap(run) if batched else run)


def _program(env, act: Callable, slots: int, batched: bool):
    try:
        return _traced(env, act, slots, batched)
    except TypeError:  # an unhashable env or act: a program of its own
        run = _trace_run(env, act, slots)
        return jax.jit(jax.vmap(run) if batched else run)


def deploy_traces(env, params, act: Callable, actor_params, key, slots: int) -> dict:
    """A policy's trajectory in an env for ``slots`` slots from a fresh reset (auto-reset after
    T), as NumPy arrays [slots, ...] of ``trace_record``'s fields."""
    traces = _program(env, act, slots, False)(params, actor_params, key)
    return jax.tree.map(np.asarray, traces)


def deploy_traces_batch(env, params, act: Callable, actor_params, keys, slots: int) -> dict:
    """``deploy_traces`` for S runs at once: params (EnvParams) [S], actor_params [S, ...],
    keys [S, 2] -> NumPy arrays [S, slots, ...] (one vmapped program)."""
    traces = _program(env, act, slots, True)(params, actor_params, keys)
    return jax.tree.map(np.asarray, traces)


__all__ = [
    "PolicyAct",
    "deploy_traces",
    "deploy_traces_batch",
    "real_slot",
    "scan_slots",
    "trace_record",
]
