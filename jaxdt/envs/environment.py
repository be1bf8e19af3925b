"""The environment contract: gymnax 1.x, without depending on gymnax at run time.

``step(key, state, action, params) -> (obs, state, reward, terminated, truncated, info)``
splits the key, calls ``step_env`` and auto-resets with ``lax.select``, with the values gymnax
1.x gives (under vmap the resets are computed only in steps where some env is done:
``Environment.auto_reset``), so gymnax's wrappers (``LogWrapper`` ...) and PureJaxRL-style code run on our
environments unchanged. We keep our own ~60-line base instead of importing gymnax's so that
gymnax stays a test-only dependency (it pulls gymnasium and seaborn).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp


class Environment(ABC):
    """Base class; subclasses implement ``step_env``, ``reset_env``, the spaces and ``name``."""

    @partial(jax.jit, static_argnums=(0,))
    def step(self, key: jax.Array, state: Any, action: Any, params: Any):
        key_step, key_reset = jax.random.split(key)
        obs_st, state_st, reward, terminated, info = self.step_env(key_step, state, action, params)
        truncated = self.is_truncated(state_st, params)
        done = jnp.logical_or(terminated, truncated)
        obs, state = self.auto_reset(done, key_reset, params, obs_st, state_st)
        info = {
            **info,
            "terminated": terminated,
            "truncated": truncated,
            "final_observation": obs_st,
        }
        return obs, state, reward, terminated, truncated, info

    def auto_reset(self, done: jax.Array, key: jax.Array, params: Any, obs: Any, state: Any):
        """(obs, state) of a fresh episode where ``done``, else the given ones: gymnax's
        branch-free ``lax.select`` of ``reset_env`` against the step's result, per env.

        Under ``vmap`` (a custom batching rule) the batch's resets are computed only in a step
        where some env is done (``lax.cond`` on any): envs that start together and truncate
        after T slots reset together, so the reset costs 1/T of what evaluating it every step
        did. The values are the same either way: the rule selects exactly as the unbatched
        function does, just skipping the draw when nothing would take it. Nested vmaps (seeds
        x envs) fall back to the select at the outer level (a batched predicate).
        """

        def reset_where_done(done, key, params, obs, state):
            obs_re, state_re = self.reset_env(key, params)
            pick = lambda x, y: jax.lax.select(done, x, y)  # noqa: E731
            return jax.tree.map(pick, obs_re, obs), jax.tree.map(pick, state_re, state)

        reset_batch = jax.custom_batching.custom_vmap(reset_where_done)

        @reset_batch.def_vmap
        def _rule(axis_size, in_batched, done, key, params, obs, state):
            axes = [jax.tree.map(lambda b: 0 if b else None, tree) for tree in in_batched]
            everyone = jax.vmap(reset_where_done, in_axes=tuple(axes), axis_size=axis_size)

            def nobody():
                spread = lambda x, b: x if b else jnp.broadcast_to(x, (axis_size, *x.shape))  # noqa: E731
                return jax.tree.map(spread, obs, in_batched[3]), jax.tree.map(
                    spread, state, in_batched[4]
                )

            out = jax.lax.cond(
                jnp.any(done), lambda: everyone(done, key, params, obs, state), nobody
            )
            return out, jax.tree.map(lambda _: True, out)

        return reset_batch(done, key, params, obs, state)

    @partial(jax.jit, static_argnums=(0,))
    def reset(self, key: jax.Array, params: Any):
        return self.reset_env(key, params)

    def is_truncated(self, state: Any, params: Any) -> jax.Array:
        return state.time >= params.max_steps_in_episode

    # --- to implement -------------------------------------------------------------------
    @abstractmethod
    def step_env(self, key, state, action, params): ...

    @abstractmethod
    def reset_env(self, key, params): ...

    @abstractmethod
    def action_space(self, params): ...

    @abstractmethod
    def observation_space(self, params): ...

    @property
    def name(self) -> str:
        return type(self).__name__

    @property
    @abstractmethod
    def default_params(self): ...
