"""The NumPy baseline (``tests/reference/numpy_fast.py``) is the same environment as the loop oracle.

``benchmarks/env_throughput.py`` times ``numpy_fast.NumpyEnv`` against jaxdt; these tests make that
comparison fair by proving the baseline steps the SAME slot: on random states, actions and
injected random draws (fading normals, arrivals), ``NumpyEnv.transition`` must equal
``numpy_step.reference_step`` (both float64) field by field: the new state, the scalar extras,
every SlotOutcome field and, for the best response (17) [I-12], the expected E and score of every
coarse and fine candidate. The chosen EA position must match too; where two candidates tie to
within 1e-9 the argmax may legitimately differ, so the test then checks the tie and replays the
oracle from NumpyEnv's choice (this is counted and must stay rare).

Also: the observation layout equals ``SecureUAV.get_obs`` on the same state; the arrival rate
equals the oracle's; the Gymnasium-style API (reset, step, auto-reset, determinism) holds.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from jaxdt.config import JAM_SCHEMES, ScenarioConfig
from tests.reference import numpy_fast
from tests.reference import numpy_step as ref

RTOL, ATOL = 1e-9, 1e-9  # both sides are float64; only summation order differs
SLOTS = 120
# a table: one row per line reads better than one item per line
STATE_KEYS = (
    "time", "uav_pos", "ea_pos", "queue", "buffer", "g2u_db", "rate_gu_e", "rate_uu_e",
    "since_served",
)  # fmt: skip
# a table: one row per line reads better than one item per line
OUTCOME_KEYS = (
    "rate_gu", "rate_gu_e", "rate_uu", "rate_uu_e", "collected", "sent", "relayed_in", "leak_gu",
    "leak_uav", "queue", "buffer", "dropped", "throughput", "eavesdropped", "secure_throughput",
)  # fmt: skip
BR_KEYS = ("coarse", "coarse_expected", "coarse_scores", "fine", "fine_expected", "fine_scores")

# a table: one row per line reads better than one item per line
SCENARIOS = {
    "paper-br": dict(),  # the benchmark's scenario: 30 GUs, 3 UAVs, best response, refine
    "br-coarse-fixed": dict(num_gus=7, num_uavs=4, ea_rings=2, ea_angles=5, ea_refine=False,
                            jam_scheme="fixed_jamming", fixed_jammer=2, area_size=300.0,
                            d_min=12.0, uav_buffer_mbit=2.0, shadow_features=5, num_hotspots=3),
    "br-small-area": dict(num_gus=12, num_uavs=2, area_size=80.0, v_max=5.0, t_fly=2.0,
                          d_min=4.0, bandwidth_hz=5e6, rician_k_db=2.0, lam=2.5, mu_e=2.0),
    "patrol-nojam": dict(num_gus=15, num_uavs=5, follower="patrol", jam_scheme="no_jamming",
                         area_size=500.0, patrol_radius_m=150.0, bs_x=250.0, bs_y=500.0),
    "nearest": dict(num_gus=5, num_uavs=3, follower="follow_nearest", area_size=200.0, d_min=8.0),
    "static-1uav": dict(num_gus=1, num_uavs=1, follower="static", shadow_features=3),
}  # fmt: skip


def oracle_cfg(cfg: ScenarioConfig) -> dict:
    d = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}
    d["jam_scheme"] = JAM_SCHEMES.index(cfg.jam_scheme)
    return d


def random_world(cfg: ScenarioConfig, rng: np.random.Generator) -> dict:
    m = cfg.shadow_features
    return {
        "gu_pos": rng.uniform(0.0, cfg.area_size, (cfg.num_gus, 2)),
        "shadow_freqs": rng.standard_normal((m, 2)) / cfg.shadow_corr_m,
        "shadow_coefs": rng.standard_normal((cfg.num_gus, 2 * m)) * cfg.shadow_std_db / np.sqrt(m),
        "hotspots": rng.uniform(0.0, cfg.area_size, (2, cfg.num_hotspots, 2)),
    }


def random_slot(cfg: ScenarioConfig, env, world: dict, rng: np.random.Generator):
    """A random state (positions that collide, sit on the border or next to the EA-UAV; empty,
    full and partial queues and buffers), action (in and beyond the speed limit) and draws."""
    q, z, area = cfg.num_gus, cfg.num_uavs, cfg.area_size
    uav = rng.uniform(0.0, area, (z, 2))
    if z > 1 and rng.random() < 0.3:  # a near collision
        uav[1] = uav[0] + rng.uniform(-1.0, 1.0, 2) * cfg.d_min
    if rng.random() < 0.2:  # on the border
        uav[0] = rng.choice([0.0, area], 2)
    ea = rng.uniform(0.0, area, 2)
    if rng.random() < 0.4:  # the EA-UAV close to a LE-UAV: unsafe candidates, p_e
        ea = uav[rng.integers(z)] + rng.uniform(-1.0, 1.0, 2) * 2.0 * cfg.d_min
    state = {
        "time": float(rng.integers(0, 200)),
        "uav_pos": np.clip(uav, 0.0, area),
        "ea_pos": np.clip(ea, 0.0, area),
        "queue": rng.exponential(2.0, q) * (rng.random(q) < 0.8),
        "buffer": rng.choice([0.0, 0.5, 1.0], z) * rng.uniform(0.0, 1.5 * cfg.uav_buffer_mbit, z),
        "since_served": rng.integers(0, 20, q).astype(np.float64),
        **world,
    }
    action = env.sample_action(rng)
    action["move"] = rng.uniform(-1.0, 1.0, (z, 2)) * rng.choice([0.0, 0.3, 1.0, 1.6])
    if rng.random() < 0.2:  # an exact max-speed move along an axis
        action["move"][0] = [1.0, 0.0]
    exo = {
        "fading_uav": rng.standard_normal((q, z, 2)),
        "fading_ea": rng.standard_normal((q, 2)),
        "arrivals": rng.poisson(1.5, q) * cfg.packet_mbit,
    }
    return state, action, exo


def _close(a, b) -> bool:
    return bool(
        np.allclose(np.asarray(a, np.float64), np.asarray(b, np.float64), rtol=RTOL, atol=ATOL)
    )


def _report(where, a, b) -> str:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return f"{where}: max|fast-ref| = {np.max(np.abs(a - b)) if a.size else 0:.3g}\n  fast={np.round(a, 9).tolist()}\n  ref ={np.round(b, 9).tolist()}"


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_transition_equals_the_loop_oracle(name):
    cfg = ScenarioConfig(**SCENARIOS[name])
    numbers = oracle_cfg(cfg)
    rng = np.random.default_rng(sum(map(ord, name)))
    world = random_world(cfg, rng)
    env = numpy_fast.NumpyEnv(cfg, seed=0, world=world)
    problems, ties = [], 0
    hits = dict.fromkeys(
        ("collected", "delivered", "eavesdropped", "dropped", "collisions", "speeding", "p_e"), 0
    )
    for t in range(SLOTS):
        s, a, e = random_slot(cfg, env, world, rng)
        fs, fx, fd = env.transition(s, a, e)
        override = None
        if cfg.follower == "best_response":
            step = ref.decode_action(numbers, a)["step"]
            uav_pos, _ = ref.fly_le_uavs(numbers, s["uav_pos"], step)
            br = ref.reference_best_response_scores(numbers, s, a, uav_pos)
            for k in BR_KEYS:
                if not _close(fd["follower"][k], br[k]):
                    problems.append(
                        _report(f"slot {t}: best response {k}", fd["follower"][k], br[k])
                    )
            if not _close(fs["ea_pos"], br["choice"]):  # an argmax between near-tied candidates
                mine = ref.candidate_score(numbers, s, uav_pos, br["dec"], br["plan"], fs["ea_pos"])
                if abs(mine - br["choice_score"]) > 1e-9 * max(1.0, abs(br["choice_score"])):
                    problems.append(_report(f"slot {t}: EA choice", fs["ea_pos"], br["choice"]))
                ties += 1
                override = fs["ea_pos"]
        rs, rx, rd = ref.reference_step(numbers, s, a, e, ea_pos_override=override)
        for k in STATE_KEYS:
            if not _close(fs[k], rs[k]):
                problems.append(_report(f"slot {t}: state {k}", fs[k], rs[k]))
        for k in rx:
            if not _close(fx[k], rx[k]):
                problems.append(_report(f"slot {t}: extras {k}", fx[k], rx[k]))
        for k in OUTCOME_KEYS:
            if not _close(fd["outcome"][k], rd["outcome"][k]):
                problems.append(
                    _report(f"slot {t}: outcome {k}", fd["outcome"][k], rd["outcome"][k])
                )
        if not _close(fd["p_e"], rd["p_e"]):
            problems.append(_report(f"slot {t}: p_e", fd["p_e"], rd["p_e"]))
        for k in ("collected", "delivered", "eavesdropped", "dropped"):
            hits[k] += rx[k] > 0
        hits["collisions"] += rx["penalty_collision"] > 0
        hits["speeding"] += rx["penalty_speed"] > 0
        hits["p_e"] += rd["p_e"] > 0
    assert not problems, f"{len(problems)} mismatches in {name}:\n" + "\n".join(problems[:6])
    assert ties <= SLOTS // 10, f"{ties} argmax ties in {SLOTS} slots"
    # the random slots reach the interesting branches
    need = ["collected", "delivered", "speeding", "eavesdropped"]
    if cfg.follower == "static":  # the others keep (best response) or stand off (2 d_m) d_m
        need.append("p_e")
    if cfg.num_uavs > 1:
        need.append("collisions")
    assert all(hits[k] > 0 for k in need), str(hits)


def test_arrival_rate_equals_the_oracle():
    cfg = ScenarioConfig(num_gus=9, num_hotspots=3, hotspot_period=37.0)
    rng = np.random.default_rng(1)
    world = random_world(cfg, rng)
    env = numpy_fast.NumpyEnv(cfg, world=world)
    for t in (0.0, 5.0, 18.5, 101.0):
        np.testing.assert_allclose(
            env._arrival_rate(t), ref.arrival_rate(oracle_cfg(cfg), world, t), rtol=1e-12
        )


@pytest.mark.parametrize("observation", ["partial", "ideal", "served"])
def test_observation_layout_equals_jax(observation):
    import jax.numpy as jnp

    from jaxdt.envs.secure_uav import EnvState, SecureUAV
    from jaxdt.envs.world import World

    cfg = ScenarioConfig(num_gus=6, num_uavs=3, observation=observation, episode_length=50)
    jenv = SecureUAV(cfg)
    params = jenv.default_params
    env = numpy_fast.NumpyEnv(cfg, seed=3)
    assert env.obs_size == jenv.obs_size
    world = {k: np.asarray(getattr(params.world, k), np.float64) for k in numpy_fast.WORLD_KEYS}
    np.testing.assert_allclose(env.world["gu_pos"], world["gu_pos"])  # the same fixed world
    rng = np.random.default_rng(0)
    env.reset()
    for _ in range(3):
        env.step(env.sample_action(rng))
    s = env.state
    jstate = EnvState(
        time=jnp.asarray(int(s["time"]), jnp.int32),
        **{k: jnp.asarray(s[k], jnp.float32) for k in STATE_KEYS[1:]},
        world=World(**{k: jnp.asarray(v, jnp.float32) for k, v in world.items()}),
    )
    expect = np.asarray(jenv.get_obs(jstate, params))
    got = env.observe(s)
    assert got.dtype == np.float32 and got.shape == expect.shape
    np.testing.assert_allclose(got, expect, rtol=2e-5, atol=2e-6)


def test_gymnasium_api_auto_reset_and_determinism():
    cfg = ScenarioConfig(num_gus=8, num_uavs=2, episode_length=7)
    runs = []
    for _ in range(2):
        env = numpy_fast.NumpyEnv(cfg, seed=5)
        rng = np.random.default_rng(9)
        obs = env.reset()
        assert obs.shape == (env.obs_size,) and obs.dtype == np.float32
        trace = [obs]
        for t in range(1, 16):
            obs, reward, terminated, truncated, info = env.step(env.sample_action(rng))
            assert np.isfinite(obs).all() and np.isfinite(reward) and terminated is False
            assert truncated == (t % 7 == 0)
            assert set(numpy_fast.INFO_KEYS) <= set(info) and "ea_reward" in info
            if truncated:  # auto-reset: a fresh episode at t = 0, the last obs in info
                assert env.state["time"] == 0.0 and obs[-1] == 0.0
                assert info["final_observation"][-1] == pytest.approx(1.0)
                np.testing.assert_allclose(env.state["buffer"], 0.0)
            else:
                assert obs[-1] == pytest.approx((t % 7) / 7)
            trace.append(obs)
        runs.append(np.stack(trace))
    np.testing.assert_array_equal(runs[0], runs[1])
