"""``make(name, **overrides) -> (env, params)``: the registry of environments."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from jaxdt.config import EnvParams, ScenarioConfig

# name -> scenario defaults on top of ScenarioConfig()
_REGISTRY: dict[str, dict[str, Any]] = {
    # the paper's deployment: one fixed hidden world (of world_seed) that a twin can learn
    "SecureUAV-v0": {},
    # a new hidden world (GUs, shadowing, hotspots) drawn from the reset key every episode
    "SecureUAV-RandomWorld-v0": {"randomize_world": True},
}


def registered() -> list[str]:
    return sorted(_REGISTRY)


def make(name: str = "SecureUAV-v0", follower_apply: Callable | None = None, **overrides: Any):
    """Build an environment and its default params; ``overrides`` are ScenarioConfig fields."""
    from jaxdt.envs.secure_uav import SecureUAV

    if name not in _REGISTRY:
        raise ValueError(f"unknown environment {name!r}; registered: {registered()}")
    cfg = ScenarioConfig().replace(**{**_REGISTRY[name], **overrides})
    env = SecureUAV(cfg, follower_apply=follower_apply)
    params: EnvParams = env.default_params
    return env, params
