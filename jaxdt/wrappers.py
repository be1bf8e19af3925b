"""A Gymnasium view of a jaxdt environment, for users outside JAX (Stable-Baselines3, ...).

    from jaxdt.wrappers import GymnasiumEnv
    env = GymnasiumEnv("SecureUAV-v0", seed=0, num_gus=10)         # ScenarioConfig overrides
    obs, info = env.reset(seed=1)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

    env = GymnasiumEnv("SecureUAV-v0", flatten=True)               # one Box action, for SB3's PPO

One environment, stepped by a jitted JAX function (compiled once per environment configuration
and shared by every wrapper of it); observations come back as ``np.float32`` arrays, rewards as
Python floats, info as a dict of Python floats (the env's per-slot scalars: secure_throughput,
eavesdropped, ea_reward, ...).

Spaces. ``observation_space`` is a ``Box`` (float32). ``action_space`` mirrors the JAX env's:
for ``SecureUAV-v0`` a ``gymnasium.spaces.Dict`` with ``move`` Box(-1, 1, (Z, 2)) and
``mode`` / ``next_hop`` / ``assoc`` MultiDiscrete (see ``jaxdt.envs.actions``).

``flatten=True`` replaces a Dict action by one ``Box(-1, 1, (n,))`` (Stable-Baselines3's PPO
takes Box or MultiDiscrete actions, not Dict). The vector is the components in the JAX space's
order (for SecureUAV: move, mode, next_hop, assoc), each flattened row-major; an entry is decoded
as follows:

- a Box entry with bounds [low, high]: ``low + (a + 1) / 2 * (high - low)`` (for ``move``,
  whose bounds are [-1, 1], the identity);
- a categorical entry with ``k`` choices (MultiDiscrete / Discrete): ``[-1, 1]`` is cut into
  ``k`` equal bins, ``min(floor((a + 1) / 2 * k), k - 1)``.

So n = 2Z + Z + Z + Q for SecureUAV; ``decode_flat(vector)`` gives the dict an action decodes to.

Randomness. ``seed`` (constructor) or ``reset(seed=s)`` sets the JAX key to ``PRNGKey(s)``;
every ``reset`` and every ``step`` then takes ``key, k = jax.random.split(key)`` and calls the JAX
env's ``reset(k, params)`` / ``step(k, state, action, params)``: the same seed and actions give
the JAX env's rewards exactly. When an episode ends the observation returned is the last one of
the episode (the JAX env's ``info["final_observation"]``); call ``reset`` to start the next.

Registration. Importing ``jaxdt.wrappers`` with gymnasium installed registers every jaxdt
environment under the ``jaxdt/`` namespace (``jaxdt/SecureUAV-v0``, ...), so that

    import jaxdt.wrappers  # noqa: F401
    env = gymnasium.make("jaxdt/SecureUAV-v0", num_gus=10)   # ScenarioConfig overrides, flatten=

works, as does ``gymnasium.make("jaxdt.wrappers:jaxdt/SecureUAV-v0")`` without the import (gymnasium
imports the module before the ``:``). Gymnasium 1.x has no plugin entry points, so nothing is
registered before some jaxdt module is imported; ``register_gymnasium()`` does it explicitly.

gymnasium is not a dependency of jaxdt (the ``test``, ``bench`` and ``sb3`` extras install it): it
is imported when ``GymnasiumEnv`` is first used, or on import of this module if it is installed.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxdt import spaces

__all__ = ["GymnasiumEnv", "flat_layout", "register_gymnasium", "to_gymnasium_space"]  # noqa: F822 (module __getattr__)

_INSTALL_HINT = "jaxdt.wrappers.GymnasiumEnv needs gymnasium, which jaxdt does not install: pip install gymnasium"


def _gymnasium():
    try:
        import gymnasium
    except ImportError as e:
        raise ImportError(_INSTALL_HINT) from e
    return gymnasium


# --- spaces ------------------------------------------------------------------------------------
def to_gymnasium_space(space: spaces.Space):
    """A jaxdt space as the gymnasium space of the same set (Box float32, MultiDiscrete int64)."""
    gs = _gymnasium().spaces
    if isinstance(space, spaces.Dict):
        return gs.Dict({k: to_gymnasium_space(v) for k, v in space.spaces.items()})
    if isinstance(space, spaces.Box):
        low = np.broadcast_to(np.asarray(space.low, np.float32), space.shape)
        high = np.broadcast_to(np.asarray(space.high, np.float32), space.shape)
        return gs.Box(low, high, space.shape, np.float32)
    if isinstance(space, spaces.MultiDiscrete):
        return gs.MultiDiscrete(np.asarray(space.nvec, np.int64))
    if isinstance(space, spaces.Discrete):
        return gs.Discrete(space.n)
    raise TypeError(f"to_gymnasium_space: unsupported space {space!r}")


def flat_layout(space: spaces.Space) -> tuple:
    """The components of ``space`` in order: ``((key, kind, shape, a, b), ...)``, hashable.

    kind "box": a, b = low, high (flattened tuples); kind "cat": a = choices per entry, b = None.
    A non-Dict space is one component with key None.
    """
    items = space.spaces.items() if isinstance(space, spaces.Dict) else [(None, space)]
    layout = []
    for key, sub in items:
        shape = tuple(int(s) for s in sub.shape)
        size = math.prod(shape)
        if isinstance(sub, spaces.Box):
            low = np.broadcast_to(np.asarray(sub.low, np.float64), shape).reshape(size)
            high = np.broadcast_to(np.asarray(sub.high, np.float64), shape).reshape(size)
            if not (np.isfinite(low).all() and np.isfinite(high).all()):
                raise ValueError(
                    f"flatten=True needs finite Box bounds; component {key!r} is unbounded"
                )
            layout.append((key, "box", shape, tuple(low.tolist()), tuple(high.tolist())))
        elif isinstance(sub, spaces.MultiDiscrete):
            layout.append(
                (key, "cat", shape, tuple(int(n) for n in np.asarray(sub.nvec).reshape(size)), None)
            )
        elif isinstance(sub, spaces.Discrete):
            layout.append((key, "cat", (), (sub.n,), None))
        else:
            raise TypeError(f"flatten=True: unsupported component {key!r}: {sub!r}")
    return tuple(layout)


def flat_size(layout: tuple) -> int:
    return sum(max(1, math.prod(shape)) for _, _, shape, _, _ in layout)


def decode_flat_jax(layout: tuple, vector: jax.Array):
    """A vector in [-1, 1]^n -> the action of the space (dict, or the single component)."""
    v = jnp.clip(jnp.asarray(vector, jnp.float32), -1.0, 1.0)
    out, i = {}, 0
    for key, kind, shape, a, b in layout:
        size = max(1, math.prod(shape))
        part = v[i : i + size]
        i += size
        u = (part + 1.0) / 2.0  # [0, 1]
        if kind == "box":
            low, high = jnp.asarray(a, jnp.float32), jnp.asarray(b, jnp.float32)
            value = low + u * (high - low)
        else:
            k = jnp.asarray(a, jnp.int32)
            value = jnp.minimum(jnp.floor(u * k).astype(jnp.int32), k - 1)
        out[key] = value.reshape(shape)
    return out[None] if list(out) == [None] else out


def cast_action(layout: tuple, action):
    """A gymnasium action (numpy, any int/float dtype) -> the JAX env's dtypes and shapes."""
    parts = {None: action} if layout[0][0] is None else action
    out = {}
    for key, kind, shape, _, _ in layout:
        dtype = jnp.float32 if kind == "box" else jnp.int32
        out[key] = jnp.asarray(parts[key], dtype).reshape(shape)
    return out[None] if list(out) == [None] else out


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def _jax_step(env, layout, flat, key, state, action, params):
    """The env's step; the episode's last observation when it ends; info without arrays."""
    action = decode_flat_jax(layout, action) if flat else action
    obs, state, reward, terminated, truncated, info = env.step(key, state, action, params)
    done = jnp.logical_or(terminated, truncated)
    if "final_observation" in info:
        obs = jnp.where(done, info["final_observation"], obs)
    scalars = {
        k: v for k, v in info.items() if k not in ("final_observation", "terminated", "truncated")
    }
    scalars = {k: v for k, v in scalars.items() if jnp.ndim(v) == 0}
    return obs, state, reward, terminated, truncated, scalars


# --- the environment class, built on first use -----------------------------------------------------
@functools.cache
def _gymnasium_env_class():
    gym = _gymnasium()

    class GymnasiumEnv(gym.Env):
        """A jaxdt env as a ``gymnasium.Env`` (one env, jitted step). See ``jaxdt.wrappers``.

        ``name_or_env``: a registered name (``jaxdt.make(name, **overrides)``) or a jaxdt
        ``Environment`` (then ``params`` default to its ``default_params``; no overrides).
        """

        metadata = {"render_modes": []}

        def __init__(
            self,
            name_or_env: Any = "SecureUAV-v0",
            seed: int = 0,
            flatten: bool = False,
            params: Any = None,
            **overrides: Any,
        ):
            import jaxdt

            if isinstance(name_or_env, str):
                if params is not None:
                    raise ValueError("pass params only with an environment object, not a name")
                env, params = jaxdt.make(name_or_env, **overrides)
            else:
                if overrides:
                    raise ValueError(
                        f"scenario overrides {sorted(overrides)} need an environment name; "
                        "for an environment object pass params= instead"
                    )
                env = name_or_env
                params = env.default_params if params is None else params
            self.jax_env, self.params = env, params
            self.flatten = bool(flatten)
            space = env.action_space(params)
            self.layout = flat_layout(space)
            if self.flatten:
                self.action_space = gym.spaces.Box(-1.0, 1.0, (flat_size(self.layout),), np.float32)
            else:
                self.action_space = to_gymnasium_space(space)
            obs_space = env.observation_space(params)
            self.observation_space = gym.spaces.Box(
                np.broadcast_to(np.asarray(obs_space.low, np.float32), obs_space.shape),
                np.broadcast_to(np.asarray(obs_space.high, np.float32), obs_space.shape),
                obs_space.shape,
                np.float32,
            )
            self.render_mode = None
            self._key = jax.random.PRNGKey(seed)
            self._state = None

        def _next_key(self) -> jax.Array:
            self._key, key = jax.random.split(self._key)
            return key

        def decode_flat(self, vector) -> Any:
            """The JAX action (dict of numpy arrays) a flat vector in [-1, 1]^n decodes to."""
            return jax.tree.map(
                np.asarray, decode_flat_jax(self.layout, np.asarray(vector, np.float32))
            )

        def reset(self, *, seed: int | None = None, options: dict | None = None):
            super().reset(seed=seed)
            if seed is not None:
                self._key = jax.random.PRNGKey(seed)
            obs, self._state = self.jax_env.reset(self._next_key(), self.params)
            return np.asarray(obs, np.float32), {}

        def step(self, action):
            if self._state is None:
                raise RuntimeError("call reset() before step()")
            if self.flatten:
                action = jnp.asarray(
                    np.asarray(action, np.float32).reshape(self.action_space.shape)
                )
            else:
                action = cast_action(self.layout, action)
            obs, self._state, reward, terminated, truncated, info = _jax_step(
                self.jax_env,
                self.layout,
                self.flatten,
                self._next_key(),
                self._state,
                action,
                self.params,
            )
            obs, reward, terminated, truncated, info = jax.device_get(
                (obs, reward, terminated, truncated, info)
            )
            return (
                np.asarray(obs, np.float32),
                float(reward),
                bool(terminated),
                bool(truncated),
                {k: float(v) for k, v in info.items()},
            )

        def render(self):
            return None

    GymnasiumEnv.__module__ = __name__
    return GymnasiumEnv


def __getattr__(name: str):
    # PEP 562: the class subclasses gymnasium.Env, so it exists only once gymnasium is imported
    if name == "GymnasiumEnv":
        return _gymnasium_env_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# --- gymnasium registry -------------------------------------------------------------------------
NAMESPACE = "jaxdt"


def register_gymnasium() -> list[str]:
    """Register every ``jaxdt.registered()`` env as gymnasium id ``jaxdt/<name>``. -> the ids.

    The entry point is ``GymnasiumEnv`` with ``name_or_env=<name>``; ``gymnasium.make``'s keyword
    arguments reach it (``seed``, ``flatten``, ScenarioConfig overrides). No ``max_episode_steps``:
    the JAX env truncates its episodes itself, so a ``TimeLimit`` would only duplicate it.
    Registering twice replaces the specs with identical ones.
    """
    import jaxdt

    gym = _gymnasium()
    ids = []
    for name in jaxdt.registered():
        env_id = f"{NAMESPACE}/{name}"
        if env_id not in gym.registry:
            gym.register(
                env_id, entry_point=f"{__name__}:GymnasiumEnv", kwargs={"name_or_env": name}
            )
        ids.append(env_id)
    return ids


def _register_if_installed() -> None:
    import importlib.util

    if importlib.util.find_spec("gymnasium") is not None:
        register_gymnasium()


_register_if_installed()
