"""Separate actor and critic MLPs (flax linen) with orthogonal initialisation.

The actor maps an observation to a distribution through a head from
``jaxdt.rl.distributions``; the critic maps it to a scalar value. They share nothing, so each
has its own parameters, optimiser and learning rate. Initialisation follows the PPO
implementation details: hidden layers orthogonal with gain sqrt(2), the policy output with
gain 0.01 (a near-uniform / centred initial policy), the value output with gain 1, zero biases.
"""

from __future__ import annotations

from collections.abc import Sequence

import distrax
import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

ACTIVATIONS = {"tanh": nn.tanh, "relu": nn.relu}


def _dense(features: int, gain: float) -> nn.Dense:
    return nn.Dense(
        features, kernel_init=nn.initializers.orthogonal(gain), bias_init=nn.initializers.zeros
    )


class MLP(nn.Module):
    """obs [..., obs_dim] -> features [..., hidden_sizes[-1]]."""

    hidden_sizes: Sequence[int] = (64, 64)
    activation: str = "tanh"

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        act = ACTIVATIONS[self.activation]
        for width in self.hidden_sizes:
            x = act(_dense(width, np.sqrt(2.0))(x))
        return x


class Actor(nn.Module):
    """obs [..., obs_dim] (+ optional action mask) -> ``distrax.Distribution`` over raw actions."""

    head: object  # a head from jaxdt.rl.distributions.make_distribution_head
    hidden_sizes: Sequence[int] = (64, 64)
    activation: str = "tanh"

    @nn.compact
    def __call__(self, obs: jax.Array, mask=None) -> distrax.Distribution:
        features = MLP(self.hidden_sizes, self.activation)(obs)
        params = _dense(self.head.param_size, 0.01)(features)
        log_std = None
        if self.head.log_std_init:  # state-independent log-stds of the Box components
            init = np.asarray(self.head.log_std_init, np.float32)
            log_std = self.param("log_std", lambda _: jnp.asarray(init))
        return self.head.distribution(params, log_std, mask)


class Critic(nn.Module):
    """obs [..., obs_dim] -> value [...]."""

    hidden_sizes: Sequence[int] = (64, 64)
    activation: str = "tanh"

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        features = MLP(self.hidden_sizes, self.activation)(obs)
        return _dense(1, 1.0)(features).squeeze(-1)


def init_actor_critic(key: jax.Array, actor: Actor, critic: Critic, obs: jax.Array) -> dict:
    """Parameters ``{"actor": ..., "critic": ...}`` from one example observation [obs_dim]."""
    key_actor, key_critic = jax.random.split(key)
    return {"actor": actor.init(key_actor, obs), "critic": critic.init(key_critic, obs)}
