"""Sharded training on a 2-device mesh (conftest gives the test process 2 host CPU devices).

The same seed and global batch give the same training on 1 and 2 devices, to float tolerance:
the partitioner changes only where sums are taken, not what is summed.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

import jaxdt
from jaxdt import parallel
from jaxdt.rl import ppo


def _max_rel(a, b) -> float:
    diffs = jax.tree.map(
        lambda x, y: float(
            np.max(np.abs(np.asarray(x) - np.asarray(y))) / (np.max(np.abs(np.asarray(x))) + 1e-6)
        ),
        a,
        b,
    )
    return max(jax.tree.leaves(diffs))


@pytest.fixture(scope="module")
def two_devices():
    if len(jax.devices()) < 2:
        pytest.fail("tests/conftest.py should have given this process 2 host CPU devices")
    return parallel.make_mesh(jax.devices()[:2])


def test_secure_uav_training_same_on_one_and_two_devices(two_devices):
    env, params = jaxdt.make("SecureUAV-v0", num_gus=8, episode_length=20)
    cfg = ppo.PPOConfig(
        total_timesteps=8 * 20 * 3,
        num_envs=8,
        num_steps=20,
        num_minibatches=2,
        hidden_sizes=(32, 32),
        log_info_keys=("secure_throughput",),
    )
    one = parallel.make_mesh(jax.devices()[:1])
    outs = {}
    for name, mesh in (("one", one), ("two", two_devices)):
        out = jax.jit(ppo.make_train(cfg, env, params, mesh=mesh))(jax.random.PRNGKey(3))
        outs[name] = out
    # the envs really were split over the two devices
    obs = outs["two"]["runner_state"].obs
    assert len(obs.sharding.device_set) == 2 and not obs.sharding.is_fully_replicated
    assert outs["two"]["train_state"].params["actor"] is not None
    p1, p2 = outs["one"]["train_state"].params, outs["two"]["train_state"].params
    assert _max_rel(p1, p2) < 1e-4
    for k in ("episode_return", "secure_throughput", "value_loss"):
        np.testing.assert_allclose(
            outs["one"]["metrics"][k], outs["two"]["metrics"][k], rtol=1e-4, atol=1e-5
        )
    # and the training moved the parameters (the comparison is not between two untouched inits)
    init = ppo.make_train(cfg, env, params).init(jax.random.PRNGKey(3)).train.params
    assert _max_rel(init, p2) > 1e-3


def test_sharded_seeds_vmapped(two_devices):
    """Seeds vmapped and envs sharded at once: each seed equals its own unsharded run."""
    import gymnax

    env, params = gymnax.make("CartPole-v1")
    cfg = ppo.PPOConfig(total_timesteps=4 * 16 * 2, num_envs=4, num_steps=16, num_minibatches=2)
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    sharded = jax.jit(jax.vmap(ppo.make_train(cfg, env, params, mesh=two_devices)))(keys)
    plain = jax.jit(jax.vmap(ppo.make_train(cfg, env, params)))(keys)
    assert _max_rel(plain["train_state"].params, sharded["train_state"].params) < 1e-4


def test_num_envs_must_divide_over_devices(two_devices):
    env, params = jaxdt.make("SecureUAV-v0", num_gus=8)
    cfg = ppo.PPOConfig(total_timesteps=300, num_envs=3, num_steps=100, num_minibatches=1)
    with pytest.raises(
        ValueError, match=r"PPOConfig.num_envs=3 must be a multiple of the number of devices \(2\)"
    ):
        ppo.make_train(cfg, env, params, mesh=two_devices)


def test_put_replicated_and_to_host_round_trip(two_devices):
    tree = {"a": np.arange(6.0).reshape(2, 3), "b": np.int32(4)}
    glob = parallel.put_replicated(tree, two_devices)
    assert glob["a"].sharding.is_fully_replicated and len(glob["a"].sharding.device_set) == 2
    back = parallel.to_host(glob)
    np.testing.assert_array_equal(back["a"], tree["a"])
    assert int(back["b"]) == 4
