"""The environment contract: gymnax 1.x, without depending on gymnax at run time.

``step(key, state, action, params) -> (obs, state, reward, terminated, truncated, info)``
splits the key, calls ``step_env`` and auto-resets branch-free with ``lax.select``, exactly as
gymnax 1.x does, so gymnax's wrappers (``LogWrapper`` ...) and PureJaxRL-style code run on our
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
        obs_re, state_re = self.reset_env(key_reset, params)
        state = jax.tree.map(lambda x, y: jax.lax.select(done, x, y), state_re, state_st)
        obs = jax.tree.map(lambda x, y: jax.lax.select(done, x, y), obs_re, obs_st)
        info = {**info, "terminated": terminated, "truncated": truncated, "final_observation": obs_st}
        return obs, state, reward, terminated, truncated, info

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
