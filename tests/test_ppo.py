"""PPO: configuration, GAE with truncation, seeds under vmap, and learning on gymnax envs.

The learning tests use environments nobody here wrote (gymnax CartPole-v1, Pendulum-v1) and
must fail for a broken learner: CartPole must climb far above the random policy's ~22, and the
same learner trained on the *negated* reward must fall below it (so the update's sign is right).
"""

from functools import partial

import chex
import gymnax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct
from gymnax.environments import environment as genv

from jaxdt import spaces
from jaxdt.rl.networks import init_actor_critic
from jaxdt.rl.ppo import PPOConfig, compute_gae, make_actor_critic, make_train

RANDOM_CARTPOLE_RETURN = 22.0  # mean episode length of the uniform policy


def final_return(metrics, last=10):
    """[seeds] mean of the per-update episode return over the last ``last`` updates."""
    return np.asarray(metrics["episode_return"])[:, -last:].mean(axis=1)


# --- configuration ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "field, value",
    [
        ("num_envs", 0),
        ("gamma", 1.5),
        ("gae_lambda", -0.1),
        ("clip_eps", 0.0),
        ("vf_clip_eps", -1.0),
        ("actor_lr", 0.0),
        ("critic_lr", 2.0),
        ("max_grad_norm", 0.0),
        ("hidden_sizes", ()),
        ("activation", "gelu"),
        ("log_every", -1),
        ("bonus_coef", 0.5),  # without a bonus_info_key
        ("num_minibatches", 3),  # does not divide 4 * 128
        ("total_timesteps", 100),  # less than one batch
    ],
)
def test_invalid_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=f"PPOConfig.{field}="):
        PPOConfig(**{field: value})


def test_paper_preset():
    cfg = PPOConfig.paper()
    assert (cfg.actor_lr, cfg.critic_lr, cfg.gamma) == (1e-4, 1e-3, 0.95)
    assert (cfg.batch_size, cfg.minibatch_size) == (1500, 150)
    assert PPOConfig.paper(total_timesteps=3000).num_updates == 2
    assert PPOConfig.paper(actor_lr=3e-4).critic_lr == 1e-3


# --- GAE ------------------------------------------------------------------------------------
def test_gae_bootstraps_on_truncation_but_not_on_termination():
    """3 steps, gamma 0.9, lambda 0.5; the episode ends at step 1 (t = 0, 1, 2).

    deltas: d0 = 1 + 0.9*1.0 - 0.5 = 1.4; d2 = 3 + 0.9*2.0 - 1.5 = 3.3;
    d1 = 2 + 0.9*4.0 - 1.0 = 4.6 if step 1 is truncated (bootstrap from V(final obs) = 4.0),
    d1 = 2 - 1.0 = 1.0 if it terminated. Either way the trace stops at step 1:
    A2 = 3.3, A1 = d1, A0 = d0 + 0.45 * A1.
    """
    rewards = jnp.array([1.0, 2.0, 3.0])
    values = jnp.array([0.5, 1.0, 1.5])
    next_values = jnp.array([1.0, 4.0, 2.0])  # V of the state each step reached, pre-reset
    no = jnp.array([False, False, False])
    at_1 = jnp.array([False, True, False])
    gae = partial(compute_gae, rewards, values, next_values, gamma=0.9, gae_lambda=0.5)

    adv, ret = gae(terminated=no, truncated=at_1)
    np.testing.assert_allclose(adv, [1.4 + 0.45 * 4.6, 4.6, 3.3], rtol=1e-6)
    np.testing.assert_allclose(ret, [1.4 + 0.45 * 4.6 + 0.5, 5.6, 4.8], rtol=1e-6)

    adv, _ = gae(terminated=at_1, truncated=no)
    np.testing.assert_allclose(adv, [1.4 + 0.45 * 1.0, 1.0, 3.3], rtol=1e-6)

    adv, _ = gae(terminated=at_1, truncated=at_1)  # a terminal state at the time limit
    np.testing.assert_allclose(adv, [1.85, 1.0, 3.3], rtol=1e-6)

    adv, _ = gae(terminated=no, truncated=no)  # one episode throughout
    a1 = 4.6 + 0.45 * 3.3
    np.testing.assert_allclose(adv, [1.4 + 0.45 * a1, a1, 3.3], rtol=1e-6)

    # Time-major batches: env 0 truncates, env 1 terminates, in one call.
    adv, _ = compute_gae(
        jnp.stack([rewards] * 2, 1),
        jnp.stack([values] * 2, 1),
        jnp.stack([next_values] * 2, 1),
        jnp.stack([no, at_1], 1),
        jnp.stack([at_1, no], 1),
        0.9,
        0.5,
    )
    np.testing.assert_allclose(adv[:, 0], [3.47, 4.6, 3.3], rtol=1e-6)
    np.testing.assert_allclose(adv[:, 1], [1.85, 1.0, 3.3], rtol=1e-6)


# --- networks under vmap ----------------------------------------------------------------------
@pytest.mark.timeout(90)
def test_network_init_vmaps_over_seeds():
    """Orthogonal init runs a QR (batched LAPACK under vmap): it must not hang, and differ by seed."""
    env, env_params = gymnax.make("CartPole-v1")
    actor, critic, _ = make_actor_critic(PPOConfig(), env, env_params)
    obs = jnp.zeros(4)
    params = jax.jit(jax.vmap(lambda k: init_actor_critic(k, actor, critic, obs)))(
        jax.random.split(jax.random.PRNGKey(0), 8)
    )
    kernel = params["actor"]["params"]["MLP_0"]["Dense_1"]["kernel"]  # [8, 64, 64]
    assert kernel.shape == (8, 64, 64)
    assert not np.allclose(kernel[0], kernel[1])
    np.testing.assert_allclose(kernel[3].T @ kernel[3], 2.0 * np.eye(64), atol=1e-4)  # gain^2


# --- learning -------------------------------------------------------------------------------
@pytest.mark.timeout(240)
def test_cartpole_learns_across_five_seeds():
    """PureJaxRL's CartPole hyperparameters at 1e5 steps (a fifth of the benchmark's budget)."""
    env, env_params = gymnax.make("CartPole-v1")
    cfg = PPOConfig(total_timesteps=100_000)
    out = jax.jit(jax.vmap(make_train(cfg, env, env_params)))(
        jax.random.split(jax.random.PRNGKey(0), 5)
    )
    metrics = out["metrics"]
    chex.assert_tree_all_finite(metrics)
    assert metrics["episode_return"].shape == (5, cfg.num_updates)
    start = np.asarray(metrics["episode_return"])[:, :3].mean()
    assert start < 2 * RANDOM_CARTPOLE_RETURN, start  # it really starts from scratch
    final = final_return(metrics)
    assert (final >= 150).sum() >= 4 and final.mean() >= 200, final
    assert int(np.asarray(metrics["timesteps"])[0, -1]) == cfg.num_updates * cfg.batch_size
    assert int(np.asarray(out["train_state"].step)[0]) == cfg.num_updates * 4 * 4


@pytest.mark.timeout(180)
def test_cartpole_with_negated_reward_learns_to_fall():
    """The same learner on -reward must do worse than random: the update has the right sign.

    Episode returns are of the env's own reward, so they measure the pole-up time.
    """
    env, env_params = gymnax.make("CartPole-v1")
    train = make_train(
        PPOConfig(total_timesteps=30_000), env, env_params, reward_fn=lambda r, info: -r
    )
    out = jax.jit(jax.vmap(train))(jax.random.split(jax.random.PRNGKey(1), 3))
    final = final_return(out["metrics"])
    assert (final < 15.0).all(), final


@pytest.mark.timeout(180)
def test_pendulum_continuous_actions_improve_over_random():
    env, env_params = gymnax.make("Pendulum-v1")
    cfg = PPOConfig(
        total_timesteps=12 * 16 * 256,
        num_envs=16,
        num_steps=256,
        num_epochs=10,
        num_minibatches=32,
        gamma=0.9,
        actor_lr=1e-3,
        critic_lr=1e-3,
        ent_coef=0.0,
        vf_clip_eps=0.0,
        reward_scale=0.1,
    )
    out = jax.jit(jax.vmap(make_train(cfg, env, env_params)))(
        jax.random.split(jax.random.PRNGKey(0), 2)
    )
    returns = np.asarray(out["metrics"]["episode_return"])
    chex.assert_tree_all_finite(out["metrics"])
    assert (returns[:, 0] < -900).all(), returns[:, 0]  # about random (~ -1200)
    assert (final_return(out["metrics"], last=3) > -700).all(), returns


# --- hooks: reward bonus, info logging, masks, truncation bootstrap, progress -------------------
@struct.dataclass
class BanditState(genv.EnvState):
    pass


@struct.dataclass
class BanditParams(genv.EnvParams):
    max_steps_in_episode: int = 5


class TruncatedBandit(genv.Environment):
    """A hybrid-action bandit: constant observation, never terminates, truncated at 5 steps.

    Actions are a ``jaxdt.spaces.Dict``: ``choice`` in {0, 1, 2} sets the env reward 1 + choice;
    ``nudge`` (Box) and ``hops`` (MultiDiscrete) are carried but ignored. info: ``penalty`` = -3
    for choice 1, ``took_2`` and ``choice`` for logging. With the bonus (coef 1 on ``penalty``)
    and choice 2 masked, the best training action is 0 (reward 1 per step), whose value under a
    correct truncation bootstrap is 1 / (1 - gamma) = 10 at gamma 0.9; a learner that treated
    the time limit as an end would find about 2.6.
    """

    @property
    def default_params(self):
        return BanditParams()

    def step_env(self, key, state, action, params):
        choice = action["choice"]
        state = BanditState(time=state.time + 1)
        info = {
            "penalty": jnp.where(choice == 1, -3.0, 0.0),
            "took_2": (choice == 2).astype(jnp.float32),
            "choice": choice.astype(jnp.float32),
            "nudge_in_box": jnp.all(jnp.abs(action["nudge"]) <= 1.0).astype(jnp.float32),
        }
        reward = 1.0 + choice.astype(jnp.float32)
        return jnp.ones(1), state, reward, jnp.array(False), info

    def reset_env(self, key, params):
        return jnp.ones(1), BanditState(time=0)

    def action_space(self, params=None):
        return spaces.Dict(
            {
                "choice": spaces.Discrete(3),
                "nudge": spaces.Box(-1.0, 1.0, (2,)),
                "hops": spaces.MultiDiscrete([2, 3]),
            }
        )


class AlternatingChain(genv.Environment):
    """Two states that alternate, A (obs 0) -> B (obs 1) -> A ..., truncated after 3 steps.

    Leaving A pays 1, leaving B pays 0, whatever the action. An episode is A, B, A and its time
    limit falls on the step A -> B: the observation before the auto-reset is B, the one after
    it is A. Under the correct bootstrap (from V(B)) the critic's fixed point is the
    never-ending chain's: V(A) = 1 / (1 - gamma^2), V(B) = gamma V(A). Bootstrapping from the
    reset observation instead gives V(A) = 6.9, treating the time limit as an end 1.7
    (gamma 0.9).
    """

    @property
    def default_params(self):
        return BanditParams(max_steps_in_episode=3)

    def step_env(self, key, state, action, params):
        reward = jnp.where(state.time % 2 == 0, 1.0, 0.0)
        state = BanditState(time=state.time + 1)
        return (state.time % 2).astype(jnp.float32)[None], state, reward, jnp.array(False), {}

    def reset_env(self, key, params):
        return jnp.zeros(1), BanditState(time=0)

    def action_space(self, params=None):
        return spaces.Discrete(2)


@pytest.mark.timeout(180)
def test_truncation_bootstraps_from_the_observation_before_the_reset():
    env = AlternatingChain()
    cfg = PPOConfig(
        total_timesteps=120 * 8 * 12,
        num_envs=8,
        num_steps=12,
        num_minibatches=2,
        gamma=0.9,
        critic_lr=1e-2,
        vf_clip_eps=0.0,
    )
    out = jax.jit(make_train(cfg, env, env.default_params))(jax.random.PRNGKey(0))
    _, critic, _ = make_actor_critic(cfg, env, env.default_params)
    value = critic.apply(out["train_state"].params["critic"], jnp.array([[0.0], [1.0]]))
    v_a = 1.0 / (1.0 - 0.9**2)
    np.testing.assert_allclose(np.asarray(value), [v_a, 0.9 * v_a], atol=0.4)


def test_unknown_info_keys_fail_when_building():
    env, env_params = gymnax.make("CartPole-v1")
    with pytest.raises(ValueError, match="secure_throughput"):
        make_train(PPOConfig(log_info_keys=("secure_throughput",)), env, env_params)
    with pytest.raises(ValueError, match="mismatch"):
        make_train(PPOConfig(bonus_info_key="mismatch", bonus_coef=0.1), env, env_params)


@pytest.mark.timeout(180)
def test_bonus_logging_masks_and_truncation_bootstrap(capfd):
    env = TruncatedBandit()
    env_params = env.default_params
    cfg = PPOConfig(
        total_timesteps=150 * 8 * 16,
        num_envs=8,
        num_steps=16,
        num_minibatches=2,
        gamma=0.9,
        actor_lr=3e-3,
        critic_lr=3e-3,
        ent_coef=0.0,
        bonus_info_key="penalty",
        bonus_coef=1.0,
        log_info_keys=("took_2", "choice", "nudge_in_box"),
        log_every=50,
    )
    train = make_train(
        cfg,
        env,
        env_params,
        action_mask_fn=lambda state, params: {"choice": jnp.array([True, True, False])},
    )
    # Env params passed to train are traced (a refitted twin reuses the compile).
    out = jax.jit(jax.vmap(train, in_axes=(0, None)))(
        jax.random.split(jax.random.PRNGKey(0), 2), env_params
    )
    m = jax.tree.map(np.asarray, out["metrics"])
    assert m["took_2"].shape == (2, cfg.num_updates) and (m["took_2"] == 0).all()  # masked
    assert (m["choice"][:, -10:].mean(1) < 0.05).all(), m["choice"][:, -10:]  # bonus avoids 1
    assert (m["nudge_in_box"] == 1).all()  # the squashed Box component stays in bounds
    np.testing.assert_allclose(m["episode_length"][:, -1], 5.0)
    # Episode returns are of the env's reward (1 + action), not of the shaped one.
    assert (np.abs(final_return(m) - 5.0) < 0.3).all(), final_return(m)

    _, critic, _ = make_actor_critic(cfg, env, env_params)
    value = jax.vmap(critic.apply, in_axes=(0, None))(
        out["train_state"].params["critic"], jnp.ones(1)
    )
    assert np.all(np.abs(np.asarray(value) - 10.0) < 1.0), value

    printed = capfd.readouterr().out
    assert "[ppo] update 50/150" in printed and "[ppo] update 150/150" in printed
