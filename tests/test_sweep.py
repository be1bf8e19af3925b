"""Scenario sweeps in one compile, and GU padding: masked GUs must change nothing."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdt
from jaxdt import parallel, sweep
from jaxdt.envs.secure_uav import SecureUAV


def test_padded_gus_change_nothing():
    """An env of 8 GUs with 3 masked == the same scenario built with 5 GUs, slot by slot."""
    small = jaxdt.ScenarioConfig(num_gus=5, episode_length=30)
    env_s, params_s = SecureUAV(small), None
    params_s = env_s.default_params
    env_p = SecureUAV(small.replace(num_gus=8))
    params_p = sweep.padded_params(env_p, small)
    space = env_p.action_space(params_p)

    def rollout(env, params, trim):
        def body(state, key):
            k_a, k_s = jax.random.split(key)
            a = space.sample(k_a)
            a = {**a, "assoc": a["assoc"][:trim]}
            _, state, r, _, _, info = env.step(k_s, state, a, params)
            keep = {k: info[k] for k in ("secure_throughput", "throughput", "eavesdropped", "generated",
                                         "collected", "delivered", "dropped", "queued", "buffered")}  # fmt: skip
            return state, (keep, r, state.uav_pos, state.ea_pos, state.queue[:5], state.buffer)

        _, state = env.reset(jax.random.PRNGKey(4), params)
        return jax.jit(lambda s: jax.lax.scan(body, s, jax.random.split(jax.random.PRNGKey(5), 40)))(state)

    _, small_out = rollout(env_s, params_s, 5)
    state_p, padded_out = rollout(env_p, params_p, 8)
    for a, b in zip(jax.tree.leaves(small_out), jax.tree.leaves(padded_out)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=2e-5, atol=1e-5)
    assert float(jnp.max(state_p.queue[5:])) == 0.0  # padded GUs never hold data
    assert float(np.sum(small_out[0]["generated"])) > 0  # the comparison is not of empty networks


def test_sweep_one_compile_matches_single_runs():
    """The grid x seeds in one program, its runs sharded over 2 devices, == each run trained alone."""
    cfg = sweep.SweepConfig(grid={"num_gus": [4, 6], "jamming_power_dbm": [18.0, 30.0]}, seeds=2,
                            total_timesteps=2 * 8 * 20, scenario={"episode_length": 20},
                            ppo={"num_envs": 8, "num_steps": 20, "num_minibatches": 2, "hidden_sizes": [16, 16]})  # fmt: skip
    res = sweep.run(cfg, mesh=parallel.make_mesh(jax.devices()[:2]), log=False)  # 8 runs, 4 per device
    assert [p["num_gus"] for p in res["points"]] == [4, 4, 6, 6]
    for m in sweep.METRICS:
        assert np.all(np.isfinite(res[m]["mean"])) and len(res[m]["per_seed"]) == 4
    # different scenarios really differ (the params reached their runs)
    assert len({round(x, 6) for x in np.ravel(res["secure_throughput"]["per_seed"])}) > 4
    from jaxdt.rl import ppo

    env, params, _ = sweep.build(cfg)
    tail = max(1, round(cfg.final_fraction * cfg.ppo_config().num_updates))
    alone_fn = jax.jit(ppo.make_train(cfg.ppo_config(), env, env.default_params))
    for scenario, seed in ((3, 1), (0, 0)):  # (num_gus 6, 30 dBm, seed 1) sat on device 1
        one = jax.tree.map(lambda x, s=scenario: x[s], params)
        alone = alone_fn(jax.random.fold_in(jax.random.PRNGKey(cfg.seed), seed), one)
        expect = float(np.asarray(alone["metrics"]["secure_throughput"])[-tail:].mean())
        assert res["secure_throughput"]["per_seed"][scenario][seed] == pytest.approx(expect, rel=1e-4, abs=1e-5)


def test_sweep_config_errors():
    with pytest.raises(ValueError, match="'num_uavs' fixes array shapes"):
        sweep.SweepConfig(grid={"num_uavs": [2, 3]})
    with pytest.raises(ValueError, match="not a ScenarioConfig field"):
        sweep.SweepConfig(grid={"jam_power": [1]})
    with pytest.raises(ValueError, match="jamming_power_dbm=99"):
        sweep.SweepConfig(grid={"jamming_power_dbm": [24.0, 99.0]})
    with pytest.raises(ValueError, match=r"grid\['lam'\]=\[\] must be a non-empty list"):
        sweep.SweepConfig(grid={"lam": []})
