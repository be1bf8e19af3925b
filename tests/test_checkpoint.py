"""Resuming PPO from a checkpoint reproduces the uninterrupted run.

N updates straight vs N/2, save (orbax), restore into an abstract template built afresh (a new
``make_train``, ``jax.eval_shape``: nothing from the first half's objects), N/2 more: final
params, optimiser state (Adam moments and counts, hence the annealed LR), RNG, env state and
per-update metrics must match. On gymnax CartPole-v1 and on SecureUAV-v0 (hybrid Dict actions).
"""

import gymnax
import jax
import numpy as np
import pytest

import jaxdt
from jaxdt.rl import checkpoint
from jaxdt.rl.ppo import PPOConfig, RunnerState, make_train

N = 4  # updates


def assert_trees_close(a, b, atol=1e-6):
    la, ta = jax.tree.flatten(a)
    lb, tb = jax.tree.flatten(b)
    assert ta == tb
    for x, y in zip(la, lb, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        assert x.shape == y.shape and x.dtype == y.dtype, (x.shape, y.shape, x.dtype, y.dtype)
        if np.issubdtype(x.dtype, np.floating):
            np.testing.assert_allclose(x, y, rtol=1e-6, atol=atol)
        else:
            np.testing.assert_array_equal(x, y)


def resume_matches(make_env, cfg, tmp_path, traced_env_params=False):
    env, env_params = make_env()
    key = jax.random.PRNGKey(3)
    pe = env_params if traced_env_params else None

    train = make_train(cfg, env, env_params)
    straight = jax.jit(train)(key, pe)

    runner, first = train.run(train.init(key, pe), N // 2)
    path = checkpoint.save(tmp_path / "half", runner)
    del runner

    # A fresh build, as a new process would have it: the template is abstract.
    env2, env_params2 = make_env()
    train2 = make_train(cfg, env2, env_params2)
    like = checkpoint.template(
        train2, jax.random.PRNGKey(0), env_params2 if traced_env_params else None
    )
    assert isinstance(like, RunnerState)
    restored = checkpoint.restore(path, like)
    assert int(restored.update) == N // 2
    resumed, second = train2.run(restored, N - N // 2)

    end = straight["runner_state"]
    assert int(resumed.update) == int(end.update) == N
    assert_trees_close(resumed.train.params, end.train.params)
    assert_trees_close(resumed.train.opt_state, end.train.opt_state)
    assert_trees_close(resumed, end)  # all of it: rng, env state, episode stats, counters
    metrics = jax.tree.map(lambda a, b: np.concatenate([a, b]), first, second)
    assert_trees_close(metrics, straight["metrics"])


@pytest.mark.timeout(240)
def test_resume_cartpole(tmp_path):
    cfg = PPOConfig(
        total_timesteps=N * 4 * 32,
        num_envs=4,
        num_steps=32,
        num_epochs=2,
        num_minibatches=2,
        hidden_sizes=(16, 16),
    )
    resume_matches(lambda: gymnax.make("CartPole-v1"), cfg, tmp_path)


@pytest.mark.timeout(400)
def test_resume_secure_uav_hybrid_actions_traced_env_params(tmp_path):
    cfg = PPOConfig(
        total_timesteps=N * 2 * 8,
        num_envs=2,
        num_steps=8,
        num_epochs=1,
        num_minibatches=2,
        hidden_sizes=(16,),
    )
    resume_matches(
        lambda: jaxdt.make("SecureUAV-v0", num_gus=6, num_uavs=2),
        cfg,
        tmp_path,
        traced_env_params=True,
    )
