"""RPPO given its chance: kappa per run as batch data (kappa = 0 is DT-PPO exactly), the bonus on
the reward's scale, the EA-motion GP with the leaders' modes, and the kappa experiment (CI size)."""

from __future__ import annotations

import json

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdt
from jaxdt import evaluation, slam, stats
from jaxdt.envs import actions
from jaxdt.envs.secure_uav import bs_position
from jaxdt.envs.twin import TwinUAV
from jaxdt.experiments import common
from jaxdt.experiments import kappa as kappa_exp
from jaxdt.rl import ppo
from jaxdt.slam import algorithm
from jaxdt.slam import fit as twin_fit
from jaxdt.twin import buffer as fusion
from jaxdt.twin import models

TINY = dict(
    rounds=2,
    deploy_slots=20,
    twin_timesteps=1600,
    gp_steps=5,
    grid_size=8,
    motion_capacity=16,
    buffer_capacity=128,
    ppo={
        "num_envs": 16,
        "num_steps": 50,
        "num_minibatches": 2,
        "num_epochs": 1,
        "hidden_sizes": [16, 16],
    },
    scenario={"num_gus": 6, "num_uavs": 2},
    bonus_scale="reward",
    log=False,
)


@pytest.fixture(scope="module")
def batches():
    """DT-PPO and DT-RPPO at kappa 0 and 2 for one seed, ONE batch of 3 runs; then the same
    batch at kappas 0 and 0.5. The twin's learner and the bonus scale must trace once for both
    batches and every round: kappa and the scale are data."""
    real_train, real_scale = ppo.make_train, twin_fit.reward_bonus_scale
    ppo.make_train = lambda *a, **k: chex.assert_max_traces(real_train(*a, **k), n=1)
    twin_fit.reward_bonus_scale = chex.assert_max_traces(real_scale, n=1)
    algorithm._CACHE.clear()
    try:
        cfg = slam.SlamConfig(**TINY)
        first = slam.run(cfg, 1, ("dt-ppo", "dt-rppo"), kappas=[0.0, 2.0])
        second = slam.run(cfg, 1, ("dt-ppo", "dt-rppo"), kappas=[0.0, 0.5])
    finally:
        ppo.make_train, twin_fit.reward_bonus_scale = real_train, real_scale
        algorithm._CACHE.clear()
    return cfg, first, second


def _same_tree(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def test_kappa_zero_is_dt_ppo_in_the_same_batch(batches):
    _, res, second = batches
    assert res.methods == ["dt-ppo", "dt-rppo", "dt-rppo"]
    assert res.kappas == [0.0, 0.0, 2.0] and res.seeds == [0, 0, 0]
    ppo_run, zero, two = res[0], res[1], res.of("dt-rppo", kappa=2.0)[0]
    assert zero.kappa == 0.0 and two.kappa == 2.0 and two.history["kappa"] == 2.0
    for k in slam.HISTORY_KEYS:  # the same program with a zero bonus: the same run, exactly
        assert ppo_run.history[k] == zero.history[k], k
    assert _same_tree(ppo_run.policy, zero.policy)
    assert all(b == 0.0 for b in zero.history["twin_bonus"])
    assert all(b > 0.0 for b in two.history["twin_bonus"])
    # another kappa elsewhere in the batch changes nothing of the other runs
    assert second.kappas == [0.0, 0.0, 0.5]
    for k in slam.HISTORY_KEYS:
        assert second[0].history[k] == ppo_run.history[k], k
    assert second[2].history["twin_bonus"] != two.history["twin_bonus"]


def test_the_batch_applies_the_reward_scale(batches):
    """bonus_scale="reward": the twin's scale is r_ref / c_ref, and the bonus the learner saw is
    kappa * scale * c (the scale is one number per run and round, so the means factor)."""
    _, res, _ = batches
    scale, prior = np.asarray(res.twin.bonus_scale), np.asarray(res.twin.prior_mismatch)
    assert np.all(np.isfinite(scale)) and np.all(scale > 0) and np.all(prior > 0)
    # c_ref includes the motion GP's prior variance amplitude^2
    amp = np.asarray(res.twin.motion.gp.params.amplitude)
    assert np.all(prior > amp**2)
    h = res[2].history
    np.testing.assert_allclose(
        h["twin_bonus"][-1], 2.0 * scale[2] * h["twin_mismatch"][-1], rtol=1e-4
    )
    rewards = np.random.default_rng(0).normal(1.0, 0.4, (3, 50)).astype(np.float32)
    got = twin_fit.reward_bonus_scale(rewards, jnp.asarray([0.5, 1.0, 2.0]))
    np.testing.assert_allclose(got, rewards.std(axis=1) / np.array([0.5, 1.0, 2.0]), rtol=1e-5)
    assert slam.SlamConfig().bonus_scale == "none" and not slam.SlamConfig().motion_modes


def test_the_scaled_bonus_is_the_unscaled_times_the_scale(batches):
    """One twin step with the same draws and action, scale 1 and scale s: the same mismatch and
    reward, the bonus times s (to float32 rounding of kappa * s)."""
    cfg, res, _ = batches
    twin = jax.tree.map(lambda a: a[2], res.twin)
    env = TwinUAV(jaxdt.ScenarioConfig().replace(**cfg.scenario))
    scen = cfg.scenario_config()
    k_reset, k_act, k_step = jax.random.split(jax.random.PRNGKey(3), 3)
    action = env.action_space().sample(k_act)
    s = 3.7

    def step(scale):
        params = env.make_params(scen, twin.replace(kappa=2.0, bonus_scale=scale))
        _, state = env.reset(k_reset, params)
        _, _, reward, _, _, info = env.step(k_step, state, action, params)
        return reward, info

    r1, i1 = step(1.0)
    rs, i_s = step(s)
    assert float(i1["mismatch"]) > 0 and float(i1["mismatch"]) == float(i_s["mismatch"])
    assert float(r1) == float(rs)  # the bonus never enters the env's reward, only PPO's
    assert float(i1["bonus"]) == float(jnp.float32(2.0) * i1["mismatch"])  # kappa * 1 * c
    np.testing.assert_allclose(float(i_s["bonus"]), s * float(i1["bonus"]), rtol=1e-6)


def test_kappas_and_the_new_fields_are_validated():
    cfg = slam.SlamConfig(**{**TINY, "rounds": 1})
    with pytest.raises(ValueError, match="kappas"):
        slam.run(cfg, 1, ["dt-rppo"], kappas=[-1.0])
    with pytest.raises(ValueError, match="kappas"):
        slam.run(cfg, 1, ["dt-rppo"], kappas=[])
    with pytest.raises(ValueError, match="only dt-rppo has a kappa"):
        slam.run(cfg, 1, ["dt-ppo"], kappas=[1.0])
    with pytest.raises(ValueError, match=r"SlamConfig.bonus_scale='std' must be one of"):
        slam.SlamConfig(bonus_scale="std")
    with pytest.raises(ValueError, match=r"SlamConfig.motion_modes='yes' must be true or false"):
        slam.SlamConfig(motion_modes="yes")


# --- the EA-motion GP with the leaders' modes ------------------------------------------------

Z, Q, AREA = 3, 4, 2000.0


def _transitions(key, n):
    """n slots where the EA-UAV's move depends on who jams only: +-30 m in x by UAV 0's mode,
    +-20 m in y by UAV 1's; positions uniform, so they say nothing about the move."""
    k1, k2, k3 = jax.random.split(key, 3)
    ea = jax.random.uniform(k1, (n, 2), minval=200.0, maxval=1800.0)
    uav = jax.random.uniform(k2, (n, Z, 2), maxval=AREA)
    jam = jax.random.bernoulli(k3, 0.5, (n, Z)).astype(jnp.float32)
    move = jnp.stack([60.0 * jam[:, 0] - 30.0, 40.0 * jam[:, 1] - 20.0], axis=-1)
    return ea, uav, ea + move, jam


@pytest.fixture(scope="module")
def mode_buffer():
    """A fusion buffer of 120 such slots, filled as the sampler fills it (from_slot + insert)."""
    ea, uav, nxt, jam = _transitions(jax.random.PRNGKey(0), 120)

    def slot(buf, t):
        payload = fusion.ChannelSample.from_slot(
            jnp.zeros((Q, Z)), jnp.zeros((Q, Z)), ea[t], uav[t], nxt[t], jam[t]
        )
        return fusion.insert(buf, uav[t], t, payload, 0.0, 10_000), None

    buf = fusion.FusionBuffer.empty(512, fusion.ChannelSample.example(Q, Z))
    buf, _ = jax.lax.scan(slot, buf, jnp.arange(120))
    return buf, (ea, uav, nxt, jam)


def test_the_buffer_keeps_the_modes_and_its_motion_view_gives_them(mode_buffer):
    buf, (_, _, _, jam) = mode_buffer
    x_blind, _, mask = fusion.ea_arrays(buf)
    x, y, mask2 = fusion.ea_arrays(buf, modes=True)
    assert x_blind.shape[-1] == 2 + 2 * Z and x.shape[-1] == 2 + 3 * Z
    assert np.array_equal(mask, mask2) and int(mask.sum()) == 120
    order = np.argsort(np.asarray(buf.time)[np.asarray(mask)])
    np.testing.assert_array_equal(np.asarray(x)[np.asarray(mask)][order, -Z:], np.asarray(jam))
    np.testing.assert_array_equal(np.asarray(x)[:, : 2 + 2 * Z], np.asarray(x_blind))
    # a sample from a slot without modes given: nobody jams
    empty = fusion.ChannelSample.from_slot(
        jnp.zeros((Q, Z)), jnp.zeros((Q, Z)), jnp.zeros(2), jnp.zeros((Z, 2)), jnp.zeros(2)
    )
    assert empty.jam.shape == (Z, Z) and not np.any(np.asarray(empty.jam))


def test_the_mode_aware_motion_gp_predicts_what_the_blind_one_cannot(mode_buffer):
    """Trained on the same buffer and asked about new transitions: the GP that sees who jams
    predicts the move; the mode-blind GP, whose inputs do not determine it, cannot."""
    buf, _ = mode_buffer
    p, keep = buf.payload, np.asarray(fusion.one_per_slot(buf))
    data = (np.asarray(p.ea_prev), np.asarray(p.uav_positions), np.asarray(p.ea_pos), keep)
    opts = {"num_steps": 30}
    blind = models.fit_motion(*data, AREA, **opts)
    aware = models.fit_motion(*data, AREA, jam=np.asarray(p.jam), **opts)
    assert not blind.modes and aware.modes and aware.gp.x.shape[-1] == 2 + 3 * Z
    ea, uav, nxt, jam = _transitions(jax.random.PRNGKey(1), 64)

    def error(model):
        pred = jax.vmap(lambda e, u, j: models.predict_motion(model, e, u, AREA, j)[0])(
            ea, uav, jam
        )
        return float(jnp.mean(jnp.linalg.norm(ea + pred - nxt, axis=-1)))

    e_blind, e_aware = error(blind), error(aware)
    assert e_blind > 20.0  # the move's size is 36 m: without the modes it is noise
    assert e_aware < 0.25 * e_blind, (e_aware, e_blind)
    with pytest.raises(ValueError, match="modes"):
        models.predict_motion(aware, ea[0], uav[0], AREA)

    # DT-SLAM's fit (make_fit, motion_modes=True) gives the twin the mode-aware GP, and the
    # twin env's EA-UAV then moves by who jams in the step's action
    fit = twin_fit.make_fit(AREA, 8, 5, 128, motion_modes=True)
    prior = models.DemandPosterior.prior(Q)
    with jax.enable_x64(True):
        twin, _, _ = jax.jit(lambda b: fit(b, jnp.zeros((2, Q)), prior, None))(buf)
    assert twin.motion.modes and twin.motion.gp.x.shape[-1] == 2 + 3 * Z
    assert error(twin.motion) < 0.25 * e_blind
    env = TwinUAV(jaxdt.ScenarioConfig(num_gus=Q, num_uavs=Z))
    params = env.make_params(env.cfg, twin)
    _, state = env.reset(jax.random.PRNGKey(2), params)
    state = state.replace(ea_pos=jnp.asarray([1000.0, 1000.0]))
    base = env.action_space().sample(jax.random.PRNGKey(4))

    def ea_move(mode):
        dec = actions.decode({**base, "mode": jnp.asarray(mode, jnp.int32)}, params)
        pos, _, _ = env.follow(state, state.uav_pos, dec, params, bs_position(params))
        return np.asarray(pos - state.ea_pos)

    jam0, none = ea_move([1, 0, 0]), ea_move([0, 0, 0])
    assert jam0[0] > 15.0 and none[0] < -15.0  # +30 m in x when UAV 0 jams, -30 m when not


# --- the experiment ----------------------------------------------------------------------------


def test_the_quick_experiment_writes_its_claims_and_figure(tmp_path):
    common._SLAM_RUNS.clear()
    folder = kappa_exp.run("kappa", out=str(tmp_path), quick=True)
    assert folder.name.startswith("kappa-quick")
    data = json.loads((folder / "kappa.json").read_text())
    for key in ("commit", "versions", "config", "seeds", "wall_s", "variants", "claims"):
        assert key in data, key
    assert data["seeds"] == 2 and data["bonus_scale"] == "reward"
    kappas = kappa_exp.KAPPAS["quick"]
    assert data["kappas"] == list(kappas) and kappas[0] == 0.0
    assert set(data["variants"]) == set(kappa_exp.MOTION)
    for variant, per in data["variants"].items():
        assert set(per) == {kappa_exp.key(k) for k in kappas}
        for k, entry in per.items():
            assert entry["per_seed"]["seeds"] == [0, 1]
            assert entry["motion_modes"] == kappa_exp.MOTION[variant]
            for mode in evaluation.MODES:
                assert len(entry["per_seed"][mode]) == 2
                assert np.isfinite(entry["eval"][mode]["mean"]), (variant, k, mode)
        assert all(b == 0.0 for b in per["kappa=0"]["twin"]["bonus_per_round"])
        for entry in per.values():  # the twin each kappa bought, per round and per seed
            twin = entry["twin"]
            assert len(twin["channel_error_db_per_round"]) == len(twin["samples_per_round"])
            assert len(twin["final_channel_error_db_per_seed"]) == 2
            assert np.all(np.isfinite(twin["final_channel_error_db_per_seed"]))
        assert all(s > 0 for s in per["kappa=1"]["twin"]["bonus_scale_per_round"])
    n_pos = len(kappas) - 1
    assert len(data["claims"]) == len(kappa_exp.MOTION) * n_pos * len(evaluation.MODES)
    assert len(data["other_differences"]) == len(kappas) * len(evaluation.MODES)
    for c in data["claims"] + data["other_differences"]:
        assert set(c) >= set(stats.CLAIM_KEYS) and c["n"] == 2
        assert c["verdict"] in stats.VERDICTS
    c = data["claims"][0]
    per = data["variants"]["blind"]
    assert c["b"] == "dt-ppo (kappa=0)" and c["direction"] == 1
    diff = np.mean(
        np.subtract(per["kappa=1"]["per_seed"]["greedy"], per["kappa=0"]["per_seed"]["greedy"])
    )
    assert c["diff_mean"] == pytest.approx(diff)
    png = (folder / "kappa.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"

    # stopped and started again: the batches resume from their checkpoints, to the same numbers
    common._SLAM_RUNS.clear()
    again = json.loads(
        (kappa_exp.run("kappa", out=str(tmp_path), quick=True) / "kappa.json").read_text()
    )
    assert again["variants"] == data["variants"]
