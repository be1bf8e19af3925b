"""The one deploy scan: a batch of trajectories is the single trajectory, run by run."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

import jaxdt
from jaxdt import rollout
from jaxdt.rl import ppo


def test_batched_traces_are_the_single_traces():
    env, params = jaxdt.make("SecureUAV-v0", num_gus=6, num_uavs=2)
    pcfg = ppo.PPOConfig(
        num_envs=4, num_steps=10, num_minibatches=2, total_timesteps=40, hidden_sizes=(8,)
    )
    act = ppo.make_policy_act(pcfg, env, params)
    actor, critic, _ = ppo.make_actor_critic(pcfg, env, params)
    _, state = env.reset(jax.random.PRNGKey(0), params)
    obs = env.get_obs(state, params)
    pols = [
        ppo.init_actor_critic(jax.random.PRNGKey(s), actor, critic, obs)["actor"] for s in (1, 2)
    ]
    keys = [jax.random.PRNGKey(3), jax.random.PRNGKey(4)]
    stack = lambda trees: jax.tree.map(lambda *x: jnp.stack(x), *trees)  # noqa: E731
    batch = rollout.deploy_traces_batch(
        env, stack([params, params]), act, stack(pols), jnp.stack(keys), 7
    )
    for i in range(2):
        one = rollout.deploy_traces(env, params, act, pols[i], keys[i], 7)
        assert set(one) == set(batch) and one["uav_pos"].shape == (7, 2, 2)
        for k in one:
            np.testing.assert_allclose(batch[k][i], one[k], rtol=1e-5, atol=1e-6, err_msg=k)
    assert not np.allclose(batch["uav_pos"][0], batch["uav_pos"][1])  # two runs, not one twice
