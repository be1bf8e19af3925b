"""PPO as one pure, jittable function (PureJaxRL's shape), for any gymnax-1.x environment.

    train = make_train(PPOConfig(...), env, env_params)
    out = jax.jit(train)(key)                  # or jax.jit(jax.vmap(train))(keys): many seeds
    out["metrics"]["episode_return"]           # [num_updates]

``train`` is nested ``lax.scan``s: updates -> rollout of ``num_envs`` environments for
``num_steps`` -> GAE (a reverse scan) -> epochs -> shuffled minibatches. What differs from a
minimal PPO:

- Truncation is not termination. A time-limit end bootstraps from the value of the observation
  before the auto-reset (``info["final_observation"]``); only ``terminated`` zeroes the
  bootstrap. Both end the GAE trace (the next transition belongs to a new episode).
- Actor and critic are separate networks with separate Adam optimisers and learning rates;
  each network's gradient is clipped to ``max_grad_norm`` on its own.
- The training reward can be shaped: ``reward_fn(reward, info)`` and/or
  ``bonus_coef * info[bonus_info_key]`` (RPPO's ``kappa * c(x)``), then ``reward_scale``.
  Episode returns in the metrics are always of the environment's own reward.
- Categorical actions can be masked: ``action_mask_fn(env_state, env_params)`` gives the mask
  for the next action (see ``jaxdt.rl.distributions``).
- ``train(key, params_of_env=None, init_params=None)``: env params passed here are traced (a
  refitted twin reuses the compile); ``init_params`` warm-starts the networks.
- Everything the loop carries is one pytree (``RunnerState``), so it can be checkpointed
  (``jaxdt.rl.checkpoint``); ``train.init(key, ...) -> RunnerState`` and jitted
  ``train.run(runner, num_updates) -> (runner, metrics)`` run training in chunks.
- ``mesh=`` (``jaxdt.parallel.make_mesh()``) shards the envs, the rollout and every minibatch
  over devices -- of one process or of many after ``jax.distributed`` -- with the networks
  replicated; XLA's partitioner inserts the gradient all-reduce. The arithmetic is the same as
  on one device (the same global batch, permutation and minibatches), so results agree across
  device counts up to float summation order.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from jaxdt import parallel
from jaxdt.rl.distributions import make_distribution_head
from jaxdt.rl.networks import ACTIVATIONS, Actor, Critic, init_actor_critic
from jaxdt.validation import check, check_keys, in_range, interval, is_int, is_number


# --- configuration ------------------------------------------------------------------------------
@dataclass(frozen=True)
class PPOConfig:
    """PPO hyperparameters. Defaults: PureJaxRL's CartPole setting; ``paper()``: the paper's."""

    total_timesteps: int = 500_000  # environment steps, all envs together
    num_envs: int = 4
    num_steps: int = 128  # rollout length per env per update
    num_epochs: int = 4
    num_minibatches: int = 4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_eps: float = 0.2  # policy ratio clip
    vf_clip_eps: float = 0.2  # value clip around the rollout's value; 0 disables
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5  # per network
    actor_lr: float = 2.5e-4
    critic_lr: float = 2.5e-4
    anneal_lr: bool = True  # linear decay to 0 over the run
    adam_eps: float = 1e-5
    normalize_advantages: bool = True  # per minibatch
    hidden_sizes: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    init_log_std: float = 0.0  # Box heads: initial log-std of the pre-squash Gaussian
    reward_scale: float = 1.0  # multiplies the (shaped) training reward
    bonus_info_key: str | None = None  # reward += bonus_coef * info[bonus_info_key]
    bonus_coef: float = 0.0
    log_info_keys: tuple[str, ...] = ()  # info entries logged as per-update means
    log_every: int = 0  # print progress every this many updates; 0 = silent

    def __post_init__(self):
        # per-field rules first (types before arithmetic), then the rules that tie fields together
        for name, value in vars(self).items():
            _check_field("PPOConfig", name, value)
        bonus_ok = self.bonus_coef == 0.0 or self.bonus_info_key is not None
        expected = "0 unless bonus_info_key names the info entry it weights"
        check("PPOConfig", "bonus_coef", self.bonus_coef, bonus_ok, expected)
        batch = self.batch_size
        divides = batch % self.num_minibatches == 0
        expected = f"a divisor of num_envs * num_steps = {batch}"
        check("PPOConfig", "num_minibatches", self.num_minibatches, divides, expected)
        enough = self.total_timesteps >= batch
        expected = f">= num_envs * num_steps = {batch}"
        check("PPOConfig", "total_timesteps", self.total_timesteps, enough, expected)

    @property
    def batch_size(self) -> int:
        """Transitions per update: ``num_envs * num_steps``."""
        return self.num_envs * self.num_steps

    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.num_minibatches

    @property
    def num_updates(self) -> int:
        return self.total_timesteps // self.batch_size

    @classmethod
    def paper(cls, **overrides) -> PPOConfig:
        """The paper's Table I: actor LR 1e-4, critic LR 1e-3, gamma 0.95, batch 1500 (the
        "replay buffer": 10 envs x 150 steps), minibatch 150. Its "epsilon ... 0.1" is read as
        PPO's clip epsilon (PPO has no epsilon-greedy). The rest are our PureJaxRL defaults.
        """
        base = dict(
            actor_lr=1e-4,
            critic_lr=1e-3,
            gamma=0.95,
            num_envs=10,
            num_steps=150,
            num_minibatches=10,
            clip_eps=0.1,
            vf_clip_eps=0.0,  # the critic's own LR is 10x the actor's: no need to hold it back
        )
        return cls(**{**base, **overrides})


# --- PPOConfig's per-field rules: (predicate, what is allowed); also used for --set ppo.KEY -----


def _ints(lo: int) -> tuple[Callable[[Any], bool], str]:
    return (lambda v: is_int(v) and v >= lo), f"an integer >= {lo}"


def _numbers(lo: float, hi: float, lo_open: bool, hi_open: bool, note: str = ""):
    if math.isinf(hi):
        allowed = f"a number {'>' if lo_open else '>='} {lo:g}{note}"
    else:
        allowed = f"a number in {interval(lo, hi, lo_open, hi_open)}{note}"
    return (lambda v: in_range(v, lo, hi, lo_open, hi_open)), allowed


def _strings(v: Any) -> bool:
    return isinstance(v, tuple) and all(isinstance(s, str) for s in v)


_INF = math.inf
_BOOL = (lambda v: isinstance(v, bool)), "a bool (true or false)"
_RULES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "total_timesteps": _ints(1),
    "num_envs": _ints(1),
    "num_steps": _ints(1),
    "num_epochs": _ints(1),
    "num_minibatches": _ints(1),
    "gamma": _numbers(0.0, 1.0, True, False),
    "gae_lambda": _numbers(0.0, 1.0, False, False),
    "clip_eps": _numbers(0.0, 1.0, True, True),
    "vf_clip_eps": _numbers(0.0, _INF, False, True, " (0 disables value clipping)"),
    "ent_coef": _numbers(0.0, _INF, False, True),
    "vf_coef": _numbers(0.0, _INF, True, True),
    "max_grad_norm": _numbers(0.0, _INF, True, True),
    "actor_lr": _numbers(0.0, 1.0, True, True),
    "critic_lr": _numbers(0.0, 1.0, True, True),
    "anneal_lr": _BOOL,
    "adam_eps": _numbers(0.0, _INF, True, True),
    "normalize_advantages": _BOOL,
    "hidden_sizes": (
        lambda v: isinstance(v, tuple) and len(v) > 0 and all(is_int(w) and w >= 1 for w in v),
        "a non-empty tuple (JSON list) of integers >= 1",
    ),
    "activation": (
        lambda v: isinstance(v, str) and v in ACTIVATIONS,
        f"one of {sorted(ACTIVATIONS)}",
    ),
    "init_log_std": _numbers(-5.0, 2.0, False, False),
    "reward_scale": _numbers(0.0, _INF, True, True),
    "bonus_info_key": (lambda v: v is None or isinstance(v, str), "null or an info key (a string)"),
    "bonus_coef": (is_number, "a finite number"),
    "log_info_keys": (_strings, "a tuple (JSON list) of info keys (strings)"),
    "log_every": _ints(0),
}
assert set(_RULES) == set(PPOConfig.__dataclass_fields__), "every PPOConfig field needs a rule"
_TUPLES = ("hidden_sizes", "log_info_keys")


def _check_field(owner: str, name: str, value: Any) -> None:
    ok, expected = _RULES[name]
    check(owner, name, value, ok(value), expected)


def validate_overrides(overrides: dict) -> None:
    """Check a dict of PPOConfig overrides (``--set ppo.KEY=VALUE``, ``SlamConfig.ppo``) before
    anything is built: an unknown key is named with the closest valid one, a value of the wrong
    type or range with what is allowed. JSON lists stand for the tuple fields (``hidden_sizes``,
    ``log_info_keys``). Rules that tie fields together (``num_minibatches`` dividing the batch)
    need the caller's defaults and are checked when the ``PPOConfig`` is built.

    Raises ``ValueError`` whose message starts with ``ppo.<field>``.
    """
    if not isinstance(overrides, dict):
        raise ValueError(f"ppo={overrides!r} must be a dict of PPOConfig fields")
    check_keys("ppo", overrides, _RULES)
    for name, value in overrides.items():
        ok, expected = _RULES[name]
        as_built = tuple(value) if name in _TUPLES and isinstance(value, list) else value
        check("ppo", name, value, ok(as_built), expected)


# --- the state the loop carries -----------------------------------------------------------------


@struct.dataclass
class TrainState:
    """Network parameters ``{"actor", "critic"}``, optimiser state and gradient-step count."""

    params: Any
    opt_state: Any
    step: jax.Array  # [] int32


@struct.dataclass
class EpisodeStats:
    """Running episode bookkeeping (environment reward, not the shaped one).

    Sums over the episodes finished in the current rollout ride in the carry (cheaper than
    per-step outputs) and are reset after each update.
    """

    returns: jax.Array  # [num_envs] return of the episode in progress
    lengths: jax.Array  # [num_envs] int32
    finished: jax.Array  # [] int32 episodes finished in this rollout
    return_sum: jax.Array  # [] their summed return
    length_sum: jax.Array  # [] their summed length
    last_return: jax.Array  # [] mean return of the last update that finished an episode
    last_length: jax.Array  # []

    @classmethod
    def zeros(cls, num_envs: int) -> EpisodeStats:
        f32, i32 = jnp.float32, jnp.int32
        return cls(
            returns=jnp.zeros(num_envs, f32),
            lengths=jnp.zeros(num_envs, i32),
            finished=jnp.zeros((), i32),
            return_sum=jnp.zeros((), f32),
            length_sum=jnp.zeros((), f32),
            last_return=jnp.zeros((), f32),
            last_length=jnp.zeros((), f32),
        )


@struct.dataclass
class RunnerState:
    """Everything ``train`` carries between updates: one pytree, checkpointable as is."""

    train: TrainState
    env_state: Any  # batched over num_envs
    obs: jax.Array  # [num_envs, obs_dim]
    rng: jax.Array
    update: jax.Array  # [] int32, completed PPO updates
    episodes: EpisodeStats
    # Env params passed to ``train`` (traced: new values, e.g. a refitted twin, reuse the
    # compile); None = the ``env_params`` given to ``make_train``, kept as compile-time constants.
    env_params: Any = None


class Transition(NamedTuple):
    """One rollout step of all envs; leaves are [num_envs, ...] (stacked to [num_steps, ...])."""

    obs: jax.Array  # [N, obs_dim] observation the action was chosen from
    raw_action: Any  # [N, ...] the sampled raw action (pre-squash for Box components)
    log_prob: jax.Array  # [N] under the rollout policy
    value: jax.Array  # [N] V(obs) under the rollout critic
    reward: jax.Array  # [N] training reward (shaped, scaled)
    terminated: jax.Array  # [N] bool: true end, no bootstrap
    truncated: jax.Array  # [N] bool: time limit, bootstrap from final_value
    final_value: jax.Array  # [N] V(next observation before the auto-reset) where truncated
    mask: Any  # action mask the action was sampled under (None without masks)
    info: dict  # the config.log_info_keys entries, [N, ...]


# --- the pieces ----------------------------------------------------------------------------------
def compute_gae(
    rewards: jax.Array,
    values: jax.Array,
    next_values: jax.Array,
    terminated: jax.Array,
    truncated: jax.Array,
    gamma: float,
    gae_lambda: float,
) -> tuple[jax.Array, jax.Array]:
    """Generalised advantage estimates over time-major arrays [T, ...].

    ``next_values[t]`` is V of the state reached at step t *before* any auto-reset. Then
    ``delta_t = r_t + gamma * (1 - terminated_t) * next_values_t - values_t`` and
    ``A_t = delta_t + gamma * lambda * (1 - done_t) * A_{t+1}`` with ``done = terminated |
    truncated``: a truncated step still bootstraps, but its trace stops (step t+1 is a new
    episode). Returns ``(advantages, returns = advantages + values)``, both [T, ...].
    """
    not_terminated = 1.0 - terminated.astype(jnp.float32)
    not_done = 1.0 - jnp.logical_or(terminated, truncated).astype(jnp.float32)
    deltas = rewards + gamma * not_terminated * next_values - values

    def backward(next_advantage, x):
        delta, carry_on = x
        advantage = delta + gamma * gae_lambda * carry_on * next_advantage
        return advantage, advantage

    _, advantages = jax.lax.scan(
        backward, jnp.zeros_like(deltas[0]), (deltas, not_done), reverse=True
    )
    return advantages, advantages + values


def make_optimizer(config: PPOConfig) -> optax.GradientTransformation:
    """Two clipped Adams, one per network, over params ``{"actor": ..., "critic": ...}``."""
    steps_per_update = config.num_epochs * config.num_minibatches

    def adam(lr: float) -> optax.GradientTransformation:
        if config.anneal_lr:
            # PureJaxRL's schedule: constant within an update, linear to 0 across updates.
            def learning_rate(count):
                return lr * (1.0 - (count // steps_per_update) / config.num_updates)
        else:
            learning_rate = lr
        return optax.chain(
            optax.clip_by_global_norm(config.max_grad_norm),
            optax.adam(learning_rate, eps=config.adam_eps),
        )

    return optax.multi_transform(
        {"actor": adam(config.actor_lr), "critic": adam(config.critic_lr)},
        {"actor": "actor", "critic": "critic"},
    )


def make_actor_critic(config: PPOConfig, env, env_params) -> tuple[Actor, Critic, Any]:
    """The networks ``make_train`` trains, and the action head: rebuild them to use a policy."""
    head = make_distribution_head(env.action_space(env_params), config.init_log_std)
    actor = Actor(head, config.hidden_sizes, config.activation)
    critic = Critic(config.hidden_sizes, config.activation)
    return actor, critic, head


def ppo_loss(params, actor: Actor, critic: Critic, batch: dict, config: PPOConfig):
    """Clipped-surrogate PPO loss on one minibatch; leaves of ``batch`` are [B, ...].

    ``batch`` holds obs, raw_action, mask, log_prob, value (old), advantage, target.
    Returns ``(total_loss, (actor_loss, value_loss, entropy, approx_kl, clip_fraction))``.
    """
    dist = actor.apply(params["actor"], batch["obs"], batch["mask"])
    log_prob = dist.log_prob(batch["raw_action"])
    entropy = dist.entropy().mean()

    advantage = batch["advantage"]
    if config.normalize_advantages:
        advantage = (advantage - advantage.mean()) / (advantage.std() + 1e-8)
    log_ratio = log_prob - batch["log_prob"]
    ratio = jnp.exp(log_ratio)
    surrogate = jnp.minimum(
        ratio * advantage, jnp.clip(ratio, 1.0 - config.clip_eps, 1.0 + config.clip_eps) * advantage
    )
    actor_loss = -surrogate.mean()

    value = critic.apply(params["critic"], batch["obs"])
    value_error = jnp.square(value - batch["target"])
    if config.vf_clip_eps > 0:
        clipped = batch["value"] + jnp.clip(
            value - batch["value"], -config.vf_clip_eps, config.vf_clip_eps
        )
        value_error = jnp.maximum(value_error, jnp.square(clipped - batch["target"]))
    value_loss = 0.5 * value_error.mean()

    total = actor_loss + config.vf_coef * value_loss - config.ent_coef * entropy
    approx_kl = ((ratio - 1.0) - log_ratio).mean()  # the low-variance k3 estimator
    clip_fraction = (jnp.abs(ratio - 1.0) > config.clip_eps).mean()
    return total, (actor_loss, value_loss, entropy, approx_kl, clip_fraction)


# --- the training function -----------------------------------------------------------------------
def make_train(
    config: PPOConfig,
    env,
    env_params,
    *,
    reward_fn: Callable[[jax.Array, dict], jax.Array] | None = None,
    action_mask_fn: Callable[[Any, Any], Any] | None = None,
    mesh=None,
) -> Callable[[jax.Array], dict]:
    """Build ``train(key) -> {"runner_state", "train_state", "metrics"}``.

    ``train.init(key, params_of_env=None, init_params=None) -> RunnerState`` and
    ``train.run(runner, num_updates) -> (runner, metrics)`` (both jitted, ``num_updates``
    static) split it into chunks: ``train`` is ``run(init(...), config.num_updates)``.

    ``reward_fn(reward [N], info) -> reward [N]`` shapes the training reward (applied to the
    batch of ``num_envs`` envs). ``action_mask_fn(env_state, env_params) -> mask`` (one env,
    unbatched) masks categorical actions. ``metrics`` are arrays [num_updates]: episode_return
    and episode_length (mean over episodes finished in the update, the previous value carried
    forward, 0 before the first), episodes (how many finished), timesteps; actor_loss,
    value_loss, entropy, approx_kl, clip_fraction of the *updated* networks on a random
    minibatch of the update (against the rollout policy and critic); one per ``log_info_keys``
    (mean over the rollout's steps and envs).

    ``mesh`` (a 1-D ``jax.sharding.Mesh``, see ``jaxdt.parallel``): envs and minibatches are
    sharded over its devices, parameters and optimiser state replicated; ``num_envs`` and the
    minibatch size must be multiples of the device count.
    """
    parallel.check_divisible("PPOConfig.num_envs", config.num_envs, mesh)
    parallel.check_divisible(
        "PPOConfig.minibatch_size (num_envs * num_steps / num_minibatches)",
        config.minibatch_size,
        mesh,
    )
    shard = lambda tree, axis=0: parallel.constrain_batch(tree, mesh, axis)  # noqa: E731
    replicate = lambda tree: parallel.constrain_replicated(tree, mesh)  # noqa: E731
    actor, critic, head = make_actor_critic(config, env, env_params)
    tx = make_optimizer(config)
    n_envs, n_steps = config.num_envs, config.num_steps
    reset_envs = jax.vmap(env.reset, in_axes=(0, None))
    step_envs = jax.vmap(env.step, in_axes=(0, 0, 0, None))
    mask_envs = None if action_mask_fn is None else jax.vmap(action_mask_fn, in_axes=(0, None))

    def probe_info(key):
        _, state = env.reset(key, env_params)
        action = env.action_space(env_params).sample(key)
        return env.step(key, state, action, env_params)[-1]

    # The info dict's keys, from shapes only: whether the env reports the pre-reset observation
    # decides the truncation bootstrap; missing logged or bonus keys fail here, not mid-trace.
    info_keys = set(jax.eval_shape(probe_info, jax.random.PRNGKey(0)))
    has_final_obs = "final_observation" in info_keys
    wanted = set(config.log_info_keys) | ({config.bonus_info_key} - {None})
    if wanted - info_keys:
        raise ValueError(
            f"info keys {sorted(wanted - info_keys)} (log_info_keys / bonus_info_key) are not in "
            f"the env's info {sorted(info_keys)}"
        )

    def training_reward(reward, info):
        reward = reward.astype(jnp.float32)
        if reward_fn is not None:
            reward = reward_fn(reward, info)
        if config.bonus_info_key is not None:
            reward = reward + config.bonus_coef * info[config.bonus_info_key]
        return config.reward_scale * reward

    def env_step(runner: RunnerState, _):
        """One action in every env: [N] transitions."""
        rng, key_action, key_env = jax.random.split(runner.rng, 3)
        params = runner.train.params
        params_env = env_params if runner.env_params is None else runner.env_params
        mask = None if mask_envs is None else mask_envs(runner.env_state, params_env)
        dist = actor.apply(params["actor"], runner.obs, mask)
        raw_action, log_prob = dist.sample_and_log_prob(seed=key_action)
        value = critic.apply(params["critic"], runner.obs)

        obs, env_state, reward, terminated, truncated, info = step_envs(
            jax.random.split(key_env, n_envs),
            runner.env_state,
            head.to_action(raw_action),
            params_env,
        )
        obs, env_state = shard((obs.astype(jnp.float32), env_state))

        done = jnp.logical_or(terminated, truncated)
        ep = runner.episodes
        ep_return = ep.returns + reward
        ep_length = ep.lengths + 1
        episodes = ep.replace(
            returns=jnp.where(done, 0.0, ep_return),
            lengths=jnp.where(done, 0, ep_length),
            finished=ep.finished + done.sum(),
            return_sum=ep.return_sum + jnp.where(done, ep_return, 0.0).sum(),
            length_sum=ep.length_sum + jnp.where(done, ep_length, 0).sum(),
        )
        if has_final_obs:
            # V(s_{t+1}) of a truncated episode needs the pre-reset observation; everywhere else
            # it is the next step's value (GAE reads it from there), so the critic runs on the
            # pre-reset observations only in the steps where some env hit its time limit.
            final_obs = info["final_observation"].astype(jnp.float32)
            final_value = jax.lax.cond(
                jnp.any(truncated),
                lambda o: critic.apply(params["critic"], o),
                lambda o: jnp.zeros(o.shape[:1], jnp.float32),
                final_obs,
            )
        else:
            final_value = jnp.zeros_like(value)
        transition = Transition(
            obs=runner.obs,
            raw_action=raw_action,
            log_prob=log_prob,
            value=value,
            reward=training_reward(reward, info),
            terminated=terminated,
            truncated=truncated,
            final_value=final_value,
            mask=mask,
            info={k: info[k] for k in config.log_info_keys},
        )
        runner = runner.replace(env_state=env_state, obs=obs, rng=rng, episodes=episodes)
        return runner, transition

    def advantages_of(traj: Transition, params, last_obs):
        """[T, N] advantages and value targets for one rollout."""
        last_value = critic.apply(params["critic"], last_obs)
        next_values = jnp.concatenate([traj.value[1:], last_value[None]], axis=0)
        if has_final_obs:
            # the step after a time limit belongs to a new episode: bootstrap from the
            # pre-reset observation's value instead
            next_values = jnp.where(traj.truncated, traj.final_value, next_values)
            terminated = traj.terminated
        else:
            # without final_observation the pre-reset state is unknown: a time limit is an end
            terminated = jnp.logical_or(traj.terminated, traj.truncated)
        return compute_gae(
            traj.reward,
            traj.value,
            next_values,
            terminated,
            traj.truncated,
            config.gamma,
            config.gae_lambda,
        )

    def minibatch_step(train: TrainState, batch):
        # Only the gradient: diagnostics come once per update (below), which keeps the inner
        # loop as lean as a minimal PPO's.
        grads = jax.grad(lambda p: ppo_loss(p, actor, critic, batch, config)[0])(train.params)
        updates, opt_state = tx.update(grads, train.opt_state, train.params)
        params = optax.apply_updates(train.params, updates)
        return TrainState(params, opt_state, train.step + 1), None

    def epoch(carry, _):
        """One pass over the batch [T*N] in shuffled minibatches."""
        train, batch, rng = carry
        rng, key = jax.random.split(rng)
        order = jax.random.permutation(key, config.batch_size)
        minibatches = jax.tree.map(
            lambda x: x[order].reshape(config.num_minibatches, -1, *x.shape[1:]), batch
        )
        # each minibatch is split over the devices: per-device gradients, XLA all-reduces them
        minibatches = shard(minibatches, axis=1)
        train, _ = jax.lax.scan(minibatch_step, train, minibatches)
        return (train, batch, rng), jax.tree.map(lambda x: x[0], minibatches)

    def update_step(runner: RunnerState, _):
        """Rollout -> GAE -> epochs of minibatch updates -> metrics for this update."""
        runner, traj = jax.lax.scan(env_step, runner, None, n_steps)
        traj = shard(traj, axis=1)  # [T, N, ...]: envs over devices
        advantages, targets = advantages_of(traj, runner.train.params, runner.obs)

        batch = {
            "obs": traj.obs,
            "raw_action": traj.raw_action,
            "mask": traj.mask,
            "log_prob": traj.log_prob,
            "value": traj.value,
            "advantage": advantages,
            "target": targets,
        }
        batch = jax.tree.map(lambda x: x.reshape(n_steps * n_envs, *x.shape[2:]), batch)
        rng, key = jax.random.split(runner.rng)
        (train, _, _), first_minibatches = jax.lax.scan(
            epoch, (runner.train, batch, key), None, config.num_epochs
        )
        # Diagnostics of the updated networks on a random minibatch of this update's batch:
        # how far the update moved the policy (approx_kl, clip_fraction), the losses reached.
        sample = jax.tree.map(lambda x: x[-1], first_minibatches)
        _, diagnostics = ppo_loss(train.params, actor, critic, sample, config)

        # Episodes finished during this rollout; carry the last mean forward if none did.
        ep = runner.episodes
        finished, some = ep.finished, ep.finished > 0
        last_return = jnp.where(some, ep.return_sum / jnp.maximum(finished, 1), ep.last_return)
        last_length = jnp.where(some, ep.length_sum / jnp.maximum(finished, 1), ep.last_length)
        zero = EpisodeStats.zeros(n_envs)
        runner = runner.replace(
            train=train,
            rng=rng,
            update=runner.update + 1,
            episodes=ep.replace(
                finished=zero.finished,
                return_sum=zero.return_sum,
                length_sum=zero.length_sum,
                last_return=last_return,
                last_length=last_length,
            ),
        )
        actor_loss, value_loss, entropy, approx_kl, clip_fraction = diagnostics
        metrics = {
            "episode_return": last_return,
            "episode_length": last_length,
            "episodes": finished,
            "timesteps": runner.update * config.batch_size,
            "actor_loss": actor_loss,
            "value_loss": value_loss,
            "entropy": entropy,
            "approx_kl": approx_kl,
            "clip_fraction": clip_fraction,
            **{k: v.mean() for k, v in traj.info.items()},
        }
        if config.log_every > 0:
            # runner.update is not batched under vmap over seeds, so this stays a real cond.
            jax.lax.cond(
                runner.update % config.log_every == 0,
                lambda m: jax.debug.callback(_print_progress, config.num_updates, m),
                lambda m: None,
                {**metrics, "update": runner.update},
            )
        return runner, metrics

    def init(key: jax.Array, params_of_env=None, init_params=None) -> RunnerState:
        """The runner state before the first update (what ``train`` starts from)."""
        ep = env_params if params_of_env is None else params_of_env
        key_init, key_reset, key_run = jax.random.split(key, 3)
        obs, env_state = reset_envs(jax.random.split(key_reset, n_envs), ep)
        obs, env_state = shard((obs.astype(jnp.float32), env_state))
        params = (
            init_actor_critic(key_init, actor, critic, obs[0])
            if init_params is None
            else init_params
        )
        params = replicate(params)
        return RunnerState(
            train=TrainState(params, replicate(tx.init(params)), jnp.zeros((), jnp.int32)),
            env_state=env_state,
            obs=obs,
            rng=key_run,
            update=jnp.zeros((), jnp.int32),
            episodes=shard(EpisodeStats.zeros(n_envs)),
            env_params=params_of_env,
        )

    def run(runner: RunnerState, num_updates: int) -> tuple[RunnerState, dict]:
        """``num_updates`` more PPO updates from ``runner`` -> (runner, metrics [num_updates]).

        The LR schedule reads the optimiser's step count (carried in ``runner``), so chunks
        of a run, resumed from a checkpoint or not, anneal exactly as one uninterrupted run.
        """
        return jax.lax.scan(update_step, runner, None, num_updates)

    def train(key: jax.Array, params_of_env=None, init_params=None) -> dict:
        """key -> results. ``params_of_env`` (default: the ``env_params`` given to make_train)
        are traced: passing new values (a refitted twin) reuses the compiled function.
        ``init_params`` ({"actor", "critic"}) warm-starts the networks (fresh optimiser)."""
        runner, metrics = run(init(key, params_of_env, init_params), config.num_updates)
        return {"runner_state": runner, "train_state": runner.train, "metrics": metrics}

    # Training in chunks (checkpoint between them, see jaxdt.rl.checkpoint):
    #   runner = train.init(key); runner, m = train.run(runner, 10); ...
    train.init = jax.jit(init)
    train.run = jax.jit(run, static_argnums=1)
    return train


def _print_progress(num_updates: int, metrics: dict) -> None:
    """Host-side progress line; under vmap over seeds each value is per seed."""

    def fmt(x, digits):
        x = np.asarray(x, np.float64)
        return f"{x:.{digits}f}" if x.ndim == 0 else np.array2string(x, precision=digits)

    update = int(np.max(metrics["update"]))
    print(
        f"[ppo] update {update}/{num_updates} | steps {int(np.max(metrics['timesteps']))} | "
        f"return {fmt(metrics['episode_return'], 1)} | value_loss {fmt(metrics['value_loss'], 3)}"
        f" | entropy {fmt(metrics['entropy'], 3)} | kl {fmt(metrics['approx_kl'], 4)}",
        flush=True,
    )


__all__ = [
    "EpisodeStats",
    "PPOConfig",
    "RunnerState",
    "TrainState",
    "Transition",
    "compute_gae",
    "make_actor_critic",
    "make_optimizer",
    "make_train",
    "ppo_loss",
]


def make_policy_act(config: PPOConfig, env, env_params, deterministic: bool = False):
    """The deployed policy of a network ``make_train`` trains: ``rollout.PolicyAct``."""
    from jaxdt.rollout import PolicyAct

    actor, _, head = make_actor_critic(config, env, env_params)
    return PolicyAct(actor, head, deterministic)
