"""Scenario sweeps in one compile, and GU/UAV padding: masked GUs and UAVs must change nothing."""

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
            keep = {
                k: info[k]
                for k in (
                    "secure_throughput",
                    "throughput",
                    "eavesdropped",
                    "generated",
                    "collected",
                    "delivered",
                    "dropped",
                    "queued",
                    "buffered",
                )
            }
            return state, (keep, r, state.uav_pos, state.ea_pos, state.queue[:5], state.buffer)

        _, state = env.reset(jax.random.PRNGKey(4), params)
        return jax.jit(
            lambda s: jax.lax.scan(body, s, jax.random.split(jax.random.PRNGKey(5), 40))
        )(state)

    _, small_out = rollout(env_s, params_s, 5)
    state_p, padded_out = rollout(env_p, params_p, 8)
    for a, b in zip(jax.tree.leaves(small_out), jax.tree.leaves(padded_out)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=2e-5, atol=1e-5)
    assert float(jnp.max(state_p.queue[5:])) == 0.0  # padded GUs never hold data
    assert float(np.sum(small_out[0]["generated"])) > 0  # the comparison is not of empty networks


KEEP = (
    "secure_throughput",
    "throughput",
    "eavesdropped",
    "generated",
    "collected",
    "delivered",
    "dropped",
    "queued",
    "buffered",
    "penalty_collision",
    "penalty_speed",
    "ea_reward",
)


@pytest.mark.parametrize("follower", ["best_response", "follow_nearest"])
def test_padded_uavs_and_gus_change_nothing(follower):
    """3 LE-UAVs / 8 GUs with 1 UAV and 3 GUs masked == the scenario built with 2 UAVs / 5 GUs,
    slot by slot, whatever the padded entries of the action say."""
    small = jaxdt.ScenarioConfig(
        num_gus=5, num_uavs=2, episode_length=50, follower=follower, d_min=200.0
    )
    env_s = SecureUAV(small)
    params_s = env_s.default_params
    env_p = SecureUAV(small.replace(num_gus=8, num_uavs=3))
    params_p = sweep.padded_params(env_p, small)
    space_s, space_p = env_s.action_space(params_s), env_p.action_space(params_p)

    def rollout(env, params, padded):
        def body(state, key):
            k_a, k_p, k_s = jax.random.split(key, 3)
            a = space_s.sample(k_a)  # an action of the small env; padding gets arbitrary values
            if padded:
                noise = space_p.sample(k_p)
                a = {
                    "move": jnp.concatenate([a["move"], noise["move"][2:]]),
                    "mode": jnp.concatenate([a["mode"], noise["mode"][2:]]),
                    "next_hop": jnp.concatenate([a["next_hop"], noise["next_hop"][2:]]),
                    "assoc": jnp.concatenate([a["assoc"], noise["assoc"][5:]]),
                }
            # the UAVs fly towards each other so that collision penalties happen
            a = {
                **a,
                "move": jnp.where(jnp.arange(a["move"].shape[0])[:, None] == 0, 0.3, a["move"]),
            }
            obs, state, r, _, _, info = env.step(k_s, state, a, params)
            return state, (
                {k: info[k] for k in KEEP},
                r,
                state.uav_pos[:2],
                state.ea_pos,
                state.queue[:5],
                state.buffer[:2],
                state.rate_gu_e[:5],
                state.rate_uu_e[:2],
                obs,
            )

        _, state = env.reset(jax.random.PRNGKey(4), params)
        if padded:  # park the padded UAV on the EA-UAV: the follower must not notice it
            state = state.replace(uav_pos=state.uav_pos.at[2].set(state.ea_pos + 1.0))
        return jax.jit(
            lambda s: jax.lax.scan(body, s, jax.random.split(jax.random.PRNGKey(5), 40))
        )(state)

    final_s, small_out = rollout(env_s, params_s, False)
    final_p, padded_out = rollout(env_p, params_p, True)
    for a, b in zip(jax.tree.leaves(small_out[:-1]), jax.tree.leaves(padded_out[:-1])):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=2e-5, atol=1e-5)
    # padded UAVs stay where they took off, never hold data or leak; padded GUs stay empty
    _, start = env_p.reset(jax.random.PRNGKey(4), params_p)
    np.testing.assert_array_equal(np.asarray(final_p.uav_pos[2]), np.asarray(start.ea_pos + 1.0))
    assert float(final_p.buffer[2]) == 0.0 and float(jnp.max(final_p.queue[5:])) == 0.0
    # the observation carries the same information: the small one's nonzero entries, rest zeros
    obs_s, obs_p = np.asarray(small_out[-1]), np.asarray(padded_out[-1])
    assert np.count_nonzero(obs_p, axis=1).tolist() == np.count_nonzero(obs_s, axis=1).tolist()
    np.testing.assert_allclose(
        np.sort(obs_p, axis=1)[:, -obs_s.shape[1] :], np.sort(obs_s, axis=1), rtol=2e-5, atol=1e-6
    )
    info = small_out[0]
    assert (
        float(np.sum(info["delivered"])) > 0 and float(np.sum(info["eavesdropped"])) > 0
    )  # a live network
    if follower == "best_response":
        assert (
            float(np.sum(info["penalty_collision"])) > 0 or float(np.sum(info["penalty_speed"])) > 0
        )


def test_action_mask_rules_out_padding():
    """Sampled under the mask, nobody picks a padded GU's or UAV's choices; unpadded: all allowed."""
    from jaxdt.envs import actions
    from jaxdt.rl import distributions

    env = SecureUAV(jaxdt.ScenarioConfig(num_gus=6, num_uavs=3))
    params = sweep.padded_params(env, env.cfg.replace(num_gus=4, num_uavs=2))
    head = distributions.make_distribution_head(env.action_space(params))
    logits = jax.random.normal(jax.random.PRNGKey(0), (500, head.param_size)) * 3.0
    dist = head.distribution(
        logits, jnp.zeros((len(head.log_std_init),)), env.action_mask(None, params)
    )
    a = head.to_action(dist.sample(seed=jax.random.PRNGKey(1)))
    assert (
        int(jnp.max(a["assoc"][:, :4])) == 2 and int(jnp.max(a["assoc"][:, 4:])) == 0
    )  # never UAV 2
    assert int(jnp.max(a["mode"][:, 2])) == 0 and int(jnp.max(a["next_hop"][:, 2])) == 0
    # UAV 0's others are (BS, UAV 1, UAV 2): hop 2 = UAV 2 is padding; UAV 1's are (BS, UAV 0, UAV 2)
    assert int(jnp.max(a["next_hop"][:, :2])) == 1 and int(jnp.min(a["next_hop"][:, :2])) == 0
    assert all(bool(jnp.all(m)) for m in actions.action_mask(env.default_params).values())


def test_sweep_one_compile_matches_single_runs():
    """The grid (GU and UAV counts padded) x seeds in one program, its runs sharded over 2 devices,
    == each run trained alone; the deployed final policies == each deployed alone."""
    cfg = sweep.SweepConfig(
        grid={"num_gus": [4, 6], "num_uavs": [1, 3]},
        seeds=2,
        deploy_slots=30,
        total_timesteps=2 * 8 * 20,
        scenario={"episode_length": 20},
        ppo={"num_envs": 8, "num_steps": 20, "num_minibatches": 2, "hidden_sizes": [16, 16]},
    )
    res = sweep.run(
        cfg, mesh=parallel.make_mesh(jax.devices()[:2]), log=False
    )  # 8 runs, 4 per device
    assert [(p["num_gus"], p["num_uavs"]) for p in res["points"]] == [
        (4, 1),
        (4, 3),
        (6, 1),
        (6, 3),
    ]
    for m in sweep.METRICS:
        assert np.all(np.isfinite(res[m]["mean"])) and len(res[m]["per_seed"]) == 4
    # different scenarios really differ (the params reached their runs)
    assert len({round(x, 6) for x in np.ravel(res["secure_throughput"]["per_seed"])}) > 4
    dep = res["deployed"]
    assert dep["slots"] == 30 and np.shape(dep["secure_throughput"]["per_seed"]) == (4, 2)
    u, e, st = (
        np.asarray(dep[m]["per_seed"]) for m in ("throughput", "eavesdropped", "secure_throughput")
    )
    assert np.all(np.isfinite(st)) and np.all(e >= 0) and np.all(u >= st) and np.all(u > 0)

    env, params, _ = sweep.build(cfg)
    assert env.cfg.num_uavs == 3 and env.cfg.num_gus == 6
    assert params.uav_mask.tolist() == [[1.0, 0.0, 0.0], [1.0, 1.0, 1.0]] * 2
    tail = max(1, round(cfg.final_fraction * cfg.ppo_config().num_updates))
    alone_fn = jax.jit(sweep.make_train(cfg, env))
    deploy_fn = jax.jit(sweep.make_deploy(cfg, env))
    for scenario, seed in ((3, 1), (0, 0)):  # (6 GUs, 3 UAVs, seed 1) sat on device 1
        one = jax.tree.map(lambda x, s=scenario: x[s], params)
        key = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), seed)
        alone = alone_fn(key, one)
        expect = float(np.asarray(alone["metrics"]["secure_throughput"])[-tail:].mean())
        assert res["secure_throughput"]["per_seed"][scenario][seed] == pytest.approx(
            expect, rel=1e-4, abs=1e-5
        )
        deployed = deploy_fn(jax.random.fold_in(key, 1), alone["train_state"].params["actor"], one)
        got = dep["secure_throughput"]["per_seed"][scenario][seed]
        assert got == pytest.approx(float(deployed["secure_throughput"]), rel=1e-3, abs=1e-4)


def test_sweep_config_errors():
    with pytest.raises(ValueError, match="'follower' fixes array shapes"):
        sweep.SweepConfig(grid={"follower": ["static", "patrol"]})
    with pytest.raises(ValueError, match="not a ScenarioConfig field"):
        sweep.SweepConfig(grid={"jam_power": [1]})
    with pytest.raises(ValueError, match="jamming_power_dbm=99"):
        sweep.SweepConfig(grid={"jamming_power_dbm": [24.0, 99.0]})
    with pytest.raises(ValueError, match=r"grid\['lam'\]=\[\] must be a non-empty list"):
        sweep.SweepConfig(grid={"lam": []})


# --- chunks: one compile for every chunk, and a killed sweep keeps its finished chunks --------

# 2 scenarios x 2 seeds = 4 runs; chunk_runs=1: 4 chunks of one run. A static eavesdropper and
# one LE-UAV: the quickest program to compile
TINY_SCENARIO = {"episode_length": 20, "follower": "static", "num_uavs": 1}
TINY = dict(
    grid={"num_gus": [4, 6]},
    seeds=2,
    deploy_slots=10,
    total_timesteps=2 * 8 * 20,
    scenario=TINY_SCENARIO,
    ppo={"num_envs": 8, "num_steps": 20, "num_minibatches": 2, "hidden_sizes": [16, 16]},
)


def _counting_traces(mp, traces: list):
    """Patch ``sweep.make_train`` so that every trace of a run's train appends to ``traces``."""
    real = sweep.make_train

    def make_train(cfg, env):
        train = real(cfg, env)

        def counted(key, params):
            traces.append(1)
            return train(key, params)

        return counted

    mp.setattr(sweep, "make_train", make_train)


def _assert_same_numbers(a, b, rtol=1e-4, atol=1e-5):
    for m in (*sweep.METRICS, "episode_return"):
        np.testing.assert_allclose(
            a[m]["per_seed"], b[m]["per_seed"], rtol=rtol, atol=atol, err_msg=m
        )
    for m in sweep.METRICS:
        np.testing.assert_allclose(a["curves"][m], b["curves"][m], rtol=rtol, atol=atol)
    if "deployed" in a or "deployed" in b:
        for m in sweep.METRICS:
            np.testing.assert_allclose(
                a["deployed"][m]["per_seed"],
                b["deployed"][m]["per_seed"],
                rtol=10 * rtol,
                atol=10 * atol,
                err_msg=f"deployed {m}",
            )


@pytest.fixture(scope="module")
def chunked(tmp_path_factory):
    """The TINY sweep in 4 chunks of one run, cached: (cfg, result, cache dir, traces)."""
    cfg = sweep.SweepConfig(**TINY, chunk_runs=1)
    cache = tmp_path_factory.mktemp("sweep-cache")
    traces: list = []
    with pytest.MonkeyPatch.context() as mp:
        _counting_traces(mp, traces)
        res = sweep.run(cfg, log=False, cache_dir=cache)
    return cfg, res, cache, len(traces)


def test_chunk_width_and_its_validation():
    cfg = sweep.SweepConfig(**TINY)
    assert cfg.chunk_runs == 0 and cfg.chunk_width() == 2 and cfg.chunk_width(2) == 2
    assert cfg.chunk_width(3) == 3  # rounded up to the device count
    three = sweep.SweepConfig(**{**TINY, "seeds": 3})
    assert three.chunk_width(2) == 4
    assert sweep.SweepConfig(**TINY, chunk_runs=3).chunk_width(2) == 4
    assert sweep.SweepConfig(**TINY, chunk_runs=100).chunk_width() == 4  # at most every run
    assert sweep.SweepConfig(**TINY, chunk_runs=100).chunk_width(3) == 6
    for bad in (-1, 1.5, True, "2"):
        with pytest.raises(ValueError, match=r"SweepConfig.chunk_runs=.* must be an integer >= 0"):
            sweep.SweepConfig(**TINY, chunk_runs=bad)


def test_chunked_sweep_is_the_one_program_sweep_and_compiles_once(chunked):
    """4 chunks of one run: traced (so compiled) once, and the same numbers as all 4 runs in one
    program (a run's key does not depend on its chunk); deployment per chunk too."""
    cfg, res, _, traces = chunked
    assert traces == 1
    assert res["chunks"] == {"runs": 1, "count": 4, "cached": 0}
    assert res["compile_s"] > 0 and res["run_s"] > 0
    whole = sweep.run(sweep.SweepConfig(**TINY, chunk_runs=100), log=False)
    assert whole["chunks"] == {"runs": 4, "count": 1, "cached": 0}
    _assert_same_numbers(res, whole)
    assert np.shape(res["deployed"]["secure_throughput"]["per_seed"]) == (2, 2)
    # the runs differ, so the comparison is not of four copies of one run
    assert len({round(x, 6) for x in np.ravel(res["secure_throughput"]["per_seed"])}) == 4


def test_a_rerun_trains_only_the_missing_or_broken_chunks(chunked, tmp_path, capsys):
    import shutil

    cfg, first, cache, _ = chunked
    shutil.copytree(cache, tmp_path, dirs_exist_ok=True)
    (folder,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert sorted(p.name for p in folder.glob("chunk-*.npz")) == [
        f"chunk-{c:05d}.npz" for c in range(4)
    ]
    assert not list(folder.glob(".*.tmp"))  # every write was renamed into place
    (folder / "chunk-00002.npz").unlink()  # never finished
    (folder / "chunk-00001.npz").write_bytes(b"PK\x03\x04 not a whole npz")  # damaged on disk
    (folder / ".chunk-00003.npz.abc.tmp").write_bytes(b"half")  # a killed writer's leftover
    capsys.readouterr()
    traces: list = []
    with pytest.MonkeyPatch.context() as mp:
        _counting_traces(mp, traces)
        again = sweep.run(cfg, log=True, cache_dir=tmp_path)
    log = capsys.readouterr().out
    assert f"[sweep] 2/4 chunks cached under {folder}" in log
    assert "chunk-00001.npz is unusable" in log
    assert "chunk 2/4 trained" in log and "chunk 3/4 trained" in log
    assert "chunk 1/4 trained" not in log and "chunk 4/4 trained" not in log
    assert len(traces) == 1 and again["chunks"]["cached"] == 2
    _assert_same_numbers(again, first, rtol=1e-6, atol=1e-7)
    # everything cached now: nothing compiled or trained
    with pytest.MonkeyPatch.context() as mp:
        traces.clear()
        _counting_traces(mp, traces)
        cached = sweep.run(cfg, log=False, cache_dir=tmp_path)
    assert traces == [] and cached["compile_s"] == 0.0 and cached["chunks"]["cached"] == 4
    _assert_same_numbers(cached, first, rtol=1e-6, atol=1e-7)
    # another config (here: its seed) is another folder of chunks
    other = sweep.SweepConfig(**TINY, chunk_runs=1, seed=1)
    assert sweep._cache_folder(other, tmp_path, 1, 1) != folder


# a sweep of 4 chunks, each long enough (about a second) for the kill to land mid-sweep, and its
# spelling on the command line
KILL_SWEEP = {
    **TINY,
    "deploy_slots": 0,
    "chunk_runs": 1,
    "total_timesteps": 25 * 32 * 20,
    "ppo": {**TINY["ppo"], "num_envs": 32},
}
KILL_ARGS = [
    "sweep", "--grid", "num_gus=4,6", "--seeds", "2", "--set", "chunk_runs=1", "--set", "total_timesteps=16000",
    "--set", "scenario.episode_length=20", "--set", "scenario.follower=static", "--set", "scenario.num_uavs=1",
    "--set", "ppo.num_envs=32", "--set", "ppo.num_steps=20", "--set", "ppo.num_minibatches=2",
    "--set", "ppo.hidden_sizes=[16,16]",
]  # fmt: skip


def _sweep_cli(out):
    import os
    import subprocess
    import sys

    env = {
        **os.environ,
        "JAX_PLATFORMS": "cpu",
        "XLA_FLAGS": os.environ.get("JAXDT_TEST_COMPILE_FLAGS", ""),
        "PYTHONUNBUFFERED": "1",
    }
    return subprocess.Popen(
        [sys.executable, "-m", "jaxdt", *KILL_ARGS, "--out", str(out)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


@pytest.mark.slow
def test_a_killed_sweep_rerun_loses_only_the_chunk_in_flight(tmp_path):
    """``jaxdt sweep`` SIGKILLed once its first chunk is on disk, then run again with the same
    arguments: the rerun loads the finished chunks, trains the rest, and its sweep.json is the
    uninterrupted sweep's."""
    import json
    import re
    import signal
    import time

    killed = _sweep_cli(tmp_path)
    deadline = time.monotonic() + 280
    while not list((tmp_path / ".cache" / "sweep").glob("*/chunk-*.npz")):
        assert killed.poll() is None, killed.stdout.read()[-3000:]
        assert time.monotonic() < deadline, "the first chunk was never written"
        time.sleep(0.01)
    killed.send_signal(signal.SIGKILL)
    killed.wait(30)
    killed.stdout.close()
    assert not (tmp_path / "sweep" / "sweep.json").exists()  # it died mid-sweep
    again = _sweep_cli(tmp_path)
    out = again.communicate(timeout=280)[0]
    assert again.returncode == 0, out[-3000:]
    cached = re.search(r"\[sweep\] (\d)/4 chunks cached under (\S+)", out)
    assert cached and 1 <= int(cached[1]) < 4, out[-3000:]
    assert str(tmp_path / ".cache" / "sweep") in cached[2]
    written = re.search(r"wrote (\S+sweep\.json)", out)[1]
    assert written.endswith("sweep-2/sweep.json")  # a new run folder; the chunks are shared
    got = json.loads(open(written).read())
    ref = sweep.run(sweep.SweepConfig(**KILL_SWEEP), log=False)  # uninterrupted, in process
    assert got["chunks"]["cached"] == int(cached[1]) and ref["chunks"]["count"] == 4
    _assert_same_numbers(got, ref)
