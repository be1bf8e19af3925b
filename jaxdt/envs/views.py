"""The Stackelberg game's two single-agent views of one ``SecureUAV`` game (gymnax 1.x contract).

Each view is the game seen by one side, the other side's policy being *data* in the view's
params, so alternating phases (leader learns, follower learns, ...) reuse one compiled learner
per side:

- ``LeaderView``: the LE-UAVs act (the env's action space and observation s^l); the EA-UAV
  moves by ``follower_act(params.follower_params, s^e, key)``.
- ``FollowerView``: the EA-UAV acts: observation s^e, action a^e = a move in [-1, 1]^2 (times
  t_f v_m per axis), reward (19); the LE-UAVs act by ``leader_act(params.leader_params, s^l,
  key)``.

Both run the network step of ``SecureUAV`` with ``follower="learned"`` and an identity
``follower_apply``: the EA-UAV's move of the slot is passed as ``follower_params`` for that one
step, so the slot, (19) and the speed rule (2b) stay exactly the env's.

Timing (Sec. IV: the leader commits first, the follower observes and responds): in a slot the
LE-UAVs choose from s^l(t), fly, and *then* the EA-UAV chooses from s^e(t), which holds the
LE-UAVs' new positions, exactly as ``SecureUAV.follow`` builds it. A ``FollowerView`` state
therefore carries the leaders' committed action for the coming slot (drawn when the previous
slot ended, or at reset), and its observation is the s^e that the action is chosen from.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxdt import spaces
from jaxdt.config import EnvParams, ScenarioConfig
from jaxdt.envs import actions, eavesdropper
from jaxdt.envs.environment import Environment
from jaxdt.envs.secure_uav import EnvState, SecureUAV, fly


def move_as_params(follower_params: Any, obs: jax.Array) -> jax.Array:
    """The identity ``follower_apply``: the move [2] *is* the follower's parameters this slot."""
    del obs
    return follower_params


def game_of(cfg: ScenarioConfig) -> SecureUAV:
    """The underlying game: ``cfg`` with a learned follower whose move is passed per slot."""
    return SecureUAV(cfg.replace(follower="learned"), follower_apply=move_as_params)


def leader_positions(state: EnvState, action: dict, params: EnvParams) -> jax.Array:
    """The LE-UAVs' positions [Z, 2] after flying ``action`` (2): the step clipped to t_f v_m."""
    return fly(state.uav_pos, actions.decode(action, params), params)


def follower_obs(state: EnvState, leader_action: dict, params: EnvParams) -> jax.Array:
    """s^e(t) [2(Z+1)+Q+Z+1] after the LE-UAVs flew ``leader_action``: what the EA-UAV acts on."""
    return eavesdropper.follower_observation(
        leader_positions(state, leader_action, params),
        state.ea_pos,
        state.rate_gu_e,
        state.rate_uu_e,
        state.time,
        params,
    )


def follower_obs_size(cfg: ScenarioConfig) -> int:
    return 2 * (cfg.num_uavs + 1) + cfg.num_gus + cfg.num_uavs + 1


class _View(Environment):
    """Shared plumbing: static hashing by (type, cfg, policy function)."""

    def __init__(self, cfg: ScenarioConfig | None, act: Callable):
        self.game = game_of(cfg or ScenarioConfig())
        self.cfg = self.game.cfg
        self.act = act

    def __hash__(self) -> int:
        return hash((type(self), self.cfg, self.act))

    def __eq__(self, other: Any) -> bool:
        return type(self) is type(other) and (self.cfg, self.act) == (other.cfg, other.act)


class LeaderView(_View):
    """The LE-UAVs' MDP: obs s^l, the hybrid action, reward r_c (18); the EA-UAV is a policy.

    ``follower_act(follower_params, obs_e [..], key) -> move [2]`` with ``follower_params`` in
    the view's params (an ``EnvParams`` whose ``follower_params`` holds them). With a key-free
    (deterministic) ``follower_act`` this is ``SecureUAV(follower="learned")`` step for step.
    info adds ``leader_reward`` (= the reward) next to the env's ``ea_reward`` (19).
    """

    def __init__(self, cfg: ScenarioConfig | None, follower_act: Callable):
        super().__init__(cfg, follower_act)

    @property
    def name(self) -> str:
        return "SecureUAV-Leader-v0"

    @property
    def default_params(self) -> EnvParams:
        return self.game.default_params

    def make_params(
        self, cfg: ScenarioConfig | None = None, follower_params: Any = None
    ) -> EnvParams:
        """EnvParams of ``cfg`` (default: the view's) holding the follower's policy parameters."""
        base = self.game.make_params((cfg or self.cfg).replace(follower="learned"))
        return base.replace(follower_params=follower_params)

    def action_space(self, params: EnvParams | None = None) -> spaces.Dict:
        return self.game.action_space(params)

    def observation_space(self, params: EnvParams | None = None) -> spaces.Box:
        return self.game.observation_space(params)

    @property
    def obs_size(self) -> int:
        return self.game.obs_size

    def reset_env(self, key: jax.Array, params: EnvParams):
        return self.game.reset_env(key, params)

    def get_obs(self, state: EnvState, params: EnvParams) -> jax.Array:
        return self.game.get_obs(state, params)

    def step_env(self, key: jax.Array, state: EnvState, action: dict, params: EnvParams):
        """The env's slot with ``key``; the follower draws its move from ``fold_in(key, 1)``."""
        obs_e = follower_obs(state, action, params)
        move = self.act(params.follower_params, obs_e, jax.random.fold_in(key, 1))
        obs, state, reward, terminated, info = self.game.step_env(
            key, state, action, params.replace(follower_params=move)
        )
        return obs, state, reward, terminated, {**info, "leader_reward": reward}


@struct.dataclass
class FollowerParams:
    """A ``FollowerView``'s params: the game's ``EnvParams`` and the leaders' policy parameters."""

    game: EnvParams
    leader_params: Any = None

    @property
    def max_steps_in_episode(self) -> jax.Array:
        return self.game.max_steps_in_episode


@struct.dataclass
class FollowerState:
    """The game's state and the LE-UAVs' action committed for the coming slot."""

    game: EnvState
    leader_action: dict

    @property
    def time(self) -> jax.Array:
        return self.game.time


class FollowerView(_View):
    """The EA-UAV's MDP (Sec. IV-B): obs s^e, action a^e = move [2] in [-1, 1], reward (19).

    ``leader_act(leader_params, obs_l [obs_size], key) -> action dict`` with ``leader_params`` in
    ``FollowerParams``. info adds ``leader_reward`` (r_c of the slot) to the env's info; a move
    of norm > 1 is clipped to t_f v_m and penalised by mu_e mu2 as in the env (2b), (20).
    """

    def __init__(self, cfg: ScenarioConfig | None, leader_act: Callable):
        super().__init__(cfg, leader_act)

    @property
    def name(self) -> str:
        return "SecureUAV-Follower-v0"

    @property
    def default_params(self) -> FollowerParams:
        return FollowerParams(game=self.game.default_params)

    def make_params(
        self, cfg: ScenarioConfig | None = None, leader_params: Any = None
    ) -> FollowerParams:
        game = self.game.make_params((cfg or self.cfg).replace(follower="learned"))
        return FollowerParams(game=game, leader_params=leader_params)

    def action_space(self, params: FollowerParams | None = None) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, (2,))

    def observation_space(self, params: FollowerParams | None = None) -> spaces.Box:
        return spaces.Box(-jnp.inf, jnp.inf, (self.obs_size,))

    @property
    def obs_size(self) -> int:
        return follower_obs_size(self.cfg)

    def commit_leader(
        self, key: jax.Array, game_state: EnvState, params: FollowerParams
    ) -> FollowerState:
        """The LE-UAVs choose the coming slot's action from s^l of ``game_state``."""
        obs_l = self.game.get_obs(game_state, params.game)
        action = self.act(params.leader_params, obs_l, key)
        return FollowerState(game=game_state, leader_action=action)

    def get_obs(self, state: FollowerState, params: FollowerParams) -> jax.Array:
        return follower_obs(state.game, state.leader_action, params.game)

    def reset_env(self, key: jax.Array, params: FollowerParams):
        """The game's reset with ``key``; the leaders commit from ``fold_in(key, 1)``."""
        _, game_state = self.game.reset_env(key, params.game)
        state = self.commit_leader(jax.random.fold_in(key, 1), game_state, params)
        return self.get_obs(state, params), state

    def step_env(
        self, key: jax.Array, state: FollowerState, action: jax.Array, params: FollowerParams
    ):
        """The env's slot with ``key`` (the committed leader action, this move); then the leaders
        commit the next slot's action from ``fold_in(key, 1)``."""
        game_params = params.game.replace(follower_params=jnp.asarray(action, jnp.float32))
        _, game_state, reward_l, terminated, info = self.game.step_env(
            key, state.game, state.leader_action, game_params
        )
        state = self.commit_leader(jax.random.fold_in(key, 1), game_state, params)
        info = {**info, "leader_reward": reward_l}
        return self.get_obs(state, params), state, info["ea_reward"], terminated, info
