"""jaxdt.evaluation: held-out, paired, full-episode evaluation of greedy and sampled policies."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdt
from jaxdt import evaluation as ev
from jaxdt import stats
from jaxdt.rl import networks, ppo

E, T = 4, 6


@pytest.fixture(scope="module")
def setup():
    env, params = jaxdt.make("SecureUAV-v0", num_gus=6, num_uavs=2, episode_length=T)
    actor, critic, head = ppo.make_actor_critic(ppo.PPOConfig(), env, params)
    _, state = env.reset(jax.random.PRNGKey(0), params)
    obs = env.get_obs(state, params)
    keys = jax.random.split(jax.random.PRNGKey(7), 2)
    # two seeds' actors; the larger output scale makes greedy and sampled actions differ clearly
    actors = [
        jax.tree.map(lambda x: 30.0 * x, networks.init_actor_critic(k, actor, critic, obs)["actor"])
        for k in keys
    ]
    acts = ev.make_acts(actor, head)
    result = ev.evaluate(env, params, acts, actors[0], ev.heldout_key(0), episodes=E)
    return env, params, actor, head, acts, actors, result


def test_heldout_key_differs_from_the_training_keys():
    for seed in (0, 1, 5):
        root = jax.random.PRNGKey(seed)
        held = np.asarray(ev.heldout_key(seed))
        training = [root, *jax.random.split(root, 2), *jax.random.split(root, 3)]
        assert all(not np.array_equal(held, np.asarray(k)) for k in training)
    assert not np.array_equal(np.asarray(ev.heldout_key(0)), np.asarray(ev.heldout_key(1)))


def test_report_shapes_and_summaries(setup):
    *_, result = setup
    assert result["episodes"] == E and result["episode_length"] == T
    assert set(result) == {"episodes", "episode_length", "greedy", "sampled", "gap"}
    for mode in ("greedy", "sampled", "gap"):
        assert set(result[mode]) == set(ev.METRICS)
        for entry in result[mode].values():
            assert entry["values"].shape == (E,)
            mean, half = stats.mean_ci(entry["values"])
            assert entry["mean"] == pytest.approx(float(mean))
            assert entry["ci95"] == pytest.approx(float(half))
    for m in ev.METRICS:  # the gap is per episode: same episodes for both modes
        np.testing.assert_allclose(
            result["gap"][m]["values"],
            result["greedy"][m]["values"] - result["sampled"][m]["values"],
            rtol=1e-6,
            atol=1e-6,
        )
    assert not np.allclose(
        result["greedy"]["reward"]["values"], result["sampled"]["reward"]["values"]
    )
    summary = ev.summary(result)
    assert set(summary) == {"greedy", "sampled", "gap"}
    assert summary["greedy"]["mean"] == result["greedy"]["secure_throughput"]["mean"]


def test_matches_a_slot_by_slot_reference(setup):
    """Episode i is ``split(key, E)[i]``: reset with its first half, slot t keys from its second."""
    env, params, _, _, acts, actors, result = setup
    step = jax.jit(env.step_env)
    for mode in ("greedy", "sampled"):
        act = jax.jit(acts[mode])
        for i in (0, E - 1):
            k_reset, k_slots = jax.random.split(jax.random.split(ev.heldout_key(0), E)[i])
            obs, state = env.reset(k_reset, params)
            total = {m: 0.0 for m in ev.METRICS}
            for k in jax.random.split(k_slots, T):
                k_act, k_env = jax.random.split(k)
                obs, state, reward, _, info = step(k_env, state, act(actors[0], obs, k_act), params)
                for m in ev.METRICS:
                    total[m] += float(reward if m == "reward" else info[m])
            for m in ev.METRICS:
                assert result[mode][m]["values"][i] == pytest.approx(
                    total[m] / T, rel=1e-4, abs=1e-5
                )


def test_episodes_do_not_depend_on_the_other_modes(setup):
    env, params, _, _, acts, actors, result = setup
    alone = ev.evaluate(
        env, params, {"greedy": acts["greedy"]}, actors[0], ev.heldout_key(0), episodes=E
    )
    assert set(alone) == {"episodes", "episode_length", "greedy"}
    for m in ev.METRICS:
        np.testing.assert_allclose(
            alone["greedy"][m]["values"], result["greedy"][m]["values"], rtol=1e-6
        )


def test_batch_over_seeds_equals_one_seed_at_a_time(setup):
    env, params, _, _, acts, actors, result = setup
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *actors)
    keys = jnp.stack([ev.heldout_key(0), ev.heldout_key(1)])
    batch = ev.evaluate_batch(env, params, acts, stacked, keys, episodes=E)
    assert batch["seeds"] == 2
    second = ev.evaluate(env, params, acts, actors[1], ev.heldout_key(1), episodes=E)
    for mode in ("greedy", "sampled", "gap"):
        for m in ev.METRICS:
            entry = batch[mode][m]
            assert entry["episodes"].shape == (2, E) and entry["values"].shape == (2,)
            for s, one in enumerate((result, second)):
                np.testing.assert_allclose(
                    entry["episodes"][s], one[mode][m]["values"], rtol=1e-4, atol=1e-5
                )
            mean, half = stats.mean_ci(entry["values"])
            assert entry["mean"] == pytest.approx(float(mean)) and entry["ci95"] == pytest.approx(
                float(half)
            )


def test_episode_length_is_checked(setup):
    env, params, _, _, acts, actors, _ = setup
    assert ev.episode_length_of(env, params, None) == T
    with pytest.raises(ValueError):
        ev.evaluate(env, params, acts, actors[0], ev.heldout_key(0), episode_length=T + 1)
    with pytest.raises(TypeError):
        ev.evaluate(env, params, acts["greedy"], actors[0], ev.heldout_key(0))


def test_batch_with_a_world_per_seed(setup):
    """params with a leading seed axis (seed s evaluated in its own world, params_axis=0)."""
    env, params, _, _, acts, actors, _ = setup
    other = env.make_params(dataclasses.replace(env.cfg, world_seed=1))
    assert not np.allclose(other.world.gu_pos, params.world.gu_pos)  # another GU layout
    stacked_params = jax.tree.map(lambda *xs: jnp.stack(xs), params, other)
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *actors)
    keys = jnp.stack([ev.heldout_key(0), ev.heldout_key(1)])
    batch = ev.evaluate_batch(
        env, stacked_params, {"greedy": acts["greedy"]}, stacked, keys, episodes=E, params_axis=0
    )
    alone = ev.evaluate(
        env, other, {"greedy": acts["greedy"]}, actors[1], ev.heldout_key(1), episodes=E
    )
    for m in ev.METRICS:
        np.testing.assert_allclose(
            batch["greedy"][m]["episodes"][1], alone["greedy"][m]["values"], rtol=1e-4, atol=1e-5
        )
