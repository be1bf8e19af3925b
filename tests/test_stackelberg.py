"""Stackelberg views and training at a tiny size.

- Both views are the env's game step for step: with the same draws, the FollowerView's reward is
  the env's ea_reward (19) and its leader_reward the env's r_c (18); the LeaderView is
  SecureUAV(follower="learned").
- The follower learns: against a fixed (untrained, i.e. random) leader, PPO on the FollowerView
  eavesdrops clearly more than the untrained (random) follower. Broken views, rewards or
  observations make this fail.
- Alternating phases compile each side's learner once per batch size (opponents, seeds and
  jamming schemes are data); the curves and the equilibrium diagnostic are well formed and
  finite.
- Seeds run as one batch, and seed s of a batch starts as the single run with PRNGKey(s):
  same initial evaluation, same first phase.
"""

from __future__ import annotations

import dataclasses
import json
import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdt
from jaxdt.envs.secure_uav import SecureUAV
from jaxdt.envs.views import FollowerView, LeaderView
from jaxdt.rl import ppo
from jaxdt.rl import stackelberg as sg

SMALL_PPO = {
    "num_envs": 16,
    "num_steps": 20,
    "num_minibatches": 2,
    "num_epochs": 4,
    "hidden_sizes": (32, 32),
}
TINY = sg.StackelbergConfig(
    scenario={"num_gus": 4, "num_uavs": 1, "episode_length": 20, "area_size": 1000.0},
    phases=2,
    leader_timesteps=640,
    follower_timesteps=3200,
    leader_ppo=SMALL_PPO,
    follower_ppo={**SMALL_PPO, "actor_lr": 1e-3},
    eval_envs=16,
    log=False,
)


# --- the views are the env's game ----------------------------------------------------------------
def follower_rule(p, obs, key):
    """A deterministic follower that depends strongly on every entry of s^e."""
    del key
    return jnp.tanh(p @ obs)


def follower_apply(p, obs):
    return follower_rule(p, obs, None)


def leader_rule(p, obs, key):
    """A deterministic leader (Z = 2, Q = 3) read off s^l."""
    del key
    h = p @ obs
    return {
        "move": jnp.tanh(h[:4]).reshape(2, 2),
        "mode": (h[4:6] > 0).astype(jnp.int32),
        "next_hop": (h[6:8] > 0).astype(jnp.int32),
        "assoc": jnp.clip(jnp.floor(1.5 * (jnp.tanh(h[8:11]) + 1)), 0, 2).astype(jnp.int32),
    }


def test_views_replay_the_env_step_for_step():
    cfg = jaxdt.ScenarioConfig(num_gus=3, num_uavs=2, episode_length=5, follower="learned")
    env = SecureUAV(cfg, follower_apply=follower_apply)
    lview, fview = LeaderView(cfg, follower_rule), FollowerView(cfg, leader_rule)
    k_l, k_f = jax.random.split(jax.random.PRNGKey(0))
    pl = 3.0 * jax.random.normal(k_l, (11, env.obs_size))
    pf = 3.0 * jax.random.normal(k_f, (2, fview.obs_size))
    p_env = env.default_params.replace(follower_params=pf)
    p_lead = lview.make_params(follower_params=pf)
    p_fol = fview.make_params(leader_params=pl)

    key = jax.random.PRNGKey(1)
    _, s_env = env.reset(key, p_env)
    _, s_lead = lview.reset(key, p_lead)
    o_fol, s_fol = fview.reset(key, p_fol)
    rewards = []
    for t in range(8):  # crosses an auto-reset at T = 5
        k = jax.random.fold_in(key, t)
        a = leader_rule(pl, env.get_obs(s_env, p_env), None)
        o_env, s_env, r_env, _, tr_env, i_env = env.step(k, s_env, a, p_env)
        o_lead, s_lead, r_lead, _, tr_lead, i_lead = lview.step(k, s_lead, a, p_lead)
        o_fol, s_fol, r_fol, _, tr_fol, i_fol = fview.step(
            k, s_fol, follower_rule(pf, o_fol, None), p_fol
        )
        # LeaderView == SecureUAV(follower="learned")
        np.testing.assert_allclose(o_lead, o_env, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(
            [r_lead, i_lead["ea_reward"]], [r_env, i_env["ea_reward"]], rtol=1e-5, atol=1e-6
        )
        # FollowerView: the same slot, its reward (19), the leaders' r_c in info, same EA path
        np.testing.assert_allclose(r_fol, i_env["ea_reward"], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(i_fol["leader_reward"], r_env, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(s_fol.game.ea_pos, s_env.ea_pos, rtol=1e-5, atol=1e-3)
        np.testing.assert_allclose(s_fol.game.uav_pos, s_env.uav_pos, rtol=1e-5, atol=1e-3)
        assert bool(tr_env) == bool(tr_lead) == bool(tr_fol) == (t == 4)
        rewards.append(float(r_fol))
    assert np.std(rewards) > 0  # the replay is not trivially constant
    assert fview.observation_space().shape == (fview.obs_size,) == (2 * 3 + 3 + 2 + 1,)
    assert fview.action_space().shape == (2,)


# --- training --------------------------------------------------------------------------------------
# chex keys its trace counter on the call stack where a function is wrapped: one helper per side
def _guard_leader(fn):
    return chex.assert_max_traces(fn, n=1)


def _guard_follower(fn):
    return chex.assert_max_traces(fn, n=1)


BUILT: list[str] = []
SEEDS = 2  # every batched call of the guarded learners uses this batch size (one trace each)


@pytest.fixture(scope="module")
def alternating():
    """A batch of two seeds per jamming scheme (the second scheme with one phase), each side's
    learner guarded against a second trace. -> the runs of both batches, four dicts."""
    real = ppo.make_train

    def guarded(config, env, *args, **kwargs):
        BUILT.append(env.name)
        guard = _guard_leader if isinstance(env, LeaderView) else _guard_follower
        return guard(real(config, env, *args, **kwargs))

    sg._CACHE.clear()
    chex.clear_trace_counter()
    ppo.make_train = guarded
    try:
        no_jamming = dataclasses.replace(sg.with_scheme(TINY, "no_jamming"), phases=1)
        runs = sg.train_stackelberg_batch(TINY, sg.seed_keys(SEEDS))
        runs += sg.train_stackelberg_batch(no_jamming, sg.seed_keys(SEEDS, start=2))
    finally:
        ppo.make_train = real
    return runs


def test_alternating_phases_compile_once_per_side(alternating):
    # one game, two learners (built once, traced once each): seeds and schemes are data
    assert len(sg._CACHE) == 1 and sorted(BUILT) == ["SecureUAV-Follower-v0", "SecureUAV-Leader-v0"]
    assert len(alternating) == 2 * SEEDS
    for out in alternating:
        phases = out["config"].phases
        sides = [p["side"] for p in out["phases"]]
        assert sides == ["leader", "follower"] * phases
        c = out["curves"]
        lp, fp = TINY.ppo_config("leader"), TINY.ppo_config("follower")
        assert len(c["step"]) == phases * (lp.num_updates + fp.num_updates)
        assert np.all(np.diff(c["step"]) > 0)
        assert out["phases"][-1]["end_step"] == c["step"][-1]
        for k in ("leader_reward", "follower_reward", "secure_throughput", "eavesdropped"):
            assert len(c[k]) == len(c["step"]) and np.isfinite(c[k]).all(), k
    # the seeds of a batch are different runs
    a, b = alternating[0]["curves"], alternating[1]["curves"]
    assert a["leader_reward"] != b["leader_reward"]


def test_equilibrium_diagnostic_is_finite(alternating):
    for out in alternating:
        eq = out["equilibrium"]
        assert set(eq) == {
            "leader",
            "follower",
            "leader_under_new_follower",
            "follower_under_new_leader",
        }
        for side in eq.values():
            assert set(side) == {"before", "after", "gain", "relative_gain", "gain_se"}
            assert all(math.isfinite(v) for v in side.values()), side
            assert side["gain"] == pytest.approx(side["after"] - side["before"], abs=1e-9)
        # the diagnostic starts from the final pair: its "before" is the last phase's evaluation
        assert eq["leader"]["before"] == pytest.approx(out["phases"][-1]["eval"]["leader_reward"])


def test_follower_learns_to_eavesdrop_a_fixed_leader(alternating):
    cfg = sg.with_scheme(TINY, "no_jamming")  # the leader always transmits: plenty to intercept
    game = sg.make_game(cfg)  # the compiled (batched) learner of the fixture: schemes are data

    def init(key, pcfg, view, params):  # SEEDS independent networks, the batch the learner takes
        return jax.vmap(lambda k: sg.init_side(k, pcfg, view, params))(jax.random.split(key, SEEDS))

    leader = init(jax.random.PRNGKey(10), game.leader_pcfg, game.leader_view, game.leader_params)
    random_follower = init(
        jax.random.PRNGKey(11), game.follower_pcfg, game.follower_view, game.follower_params
    )
    follower = random_follower
    for i in range(6):  # six warm-started phases (19k steps) against the same fixed leader
        keys = jax.random.split(jax.random.PRNGKey(20 + i), SEEDS)
        follower = game.train_follower(keys, game.follower_params, leader["actor"], follower)[
            "train_state"
        ].params
    keys = jax.random.split(jax.random.PRNGKey(99), SEEDS)
    before = game.evaluate(leader["actor"], random_follower["actor"], game.leader_params, keys)
    after = game.evaluate(leader["actor"], follower["actor"], game.leader_params, keys)
    for s in range(SEEDS):  # every seed of the batch learns
        gain = sg.paired_gain(before["follower_reward"][s], after["follower_reward"][s])
        assert gain["gain"] > 4 * gain["gain_se"] and gain["relative_gain"] > 0.1, (s, gain)
        # it eavesdrops more, and so the leaders' secure throughput falls
        assert float(after["eavesdropped"][s].mean()) > float(before["eavesdropped"][s].mean())
        assert float(after["secure_throughput"][s].mean()) < float(
            before["secure_throughput"][s].mean()
        )


def test_seed_of_a_batch_starts_as_the_single_run(alternating):
    """Seed 1 of the fixture's batch of 2 vs ``train_stackelberg(cfg, PRNGKey(1))``: the same
    initial evaluation and the same first (leader) phase, curves and evaluation."""
    # the fixture's learners allow one trace, of batch size SEEDS; a single run is batch size 1
    sg._CACHE.clear()
    single = sg.train_stackelberg(
        dataclasses.replace(TINY, phases=1, diagnostic=False), jax.random.PRNGKey(1)
    )
    batched = alternating[1]
    close = dict(rtol=1e-4, atol=1e-6)
    for k, v in single["initial_eval"].items():
        np.testing.assert_allclose(batched["initial_eval"][k], v, **close, err_msg=k)
    first = [i for i, p in enumerate(batched["curves"]["phase"]) if p == 0]
    assert [i for i, p in enumerate(single["curves"]["phase"]) if p == 0] == first
    for k in ("step", "leader_reward", "follower_reward", "secure_throughput", "eavesdropped"):
        b = np.asarray(batched["curves"][k])[first]
        np.testing.assert_allclose(b, np.asarray(single["curves"][k])[first], **close, err_msg=k)
    for k, v in single["phases"][0]["eval"].items():
        np.testing.assert_allclose(batched["phases"][0]["eval"][k], v, **close, err_msg=k)
    with pytest.raises(ValueError, match="keys must be"):
        sg.train_stackelberg_batch(TINY, jax.random.PRNGKey(0))  # one key, not [S, 2]


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="StackelbergConfig.phases"):
        sg.StackelbergConfig(phases=0)
    with pytest.raises(ValueError, match="num_guss"):
        sg.StackelbergConfig(scenario={"num_guss": 3})
    with pytest.raises(ValueError, match="PPOConfig.gamma"):
        sg.StackelbergConfig(follower_ppo={"gamma": 2.0})
    assert dataclasses.replace(TINY, phases=1).phases == 1


def test_phase_gains_and_the_figure_from_real_runs(alternating, tmp_path):
    """The summary's per-phase gains: each phase's side, its reward against the opponent it
    faces before the phase (the previous phase's evaluation) and after it, averaged over seeds;
    the figure draws them."""
    from jaxdt.experiments import stackelberg as exp

    runs = [dict(r) for r in alternating[:SEEDS]]
    for r in runs:
        for k in ("leader_params", "follower_params", "config"):
            r.pop(k, None)
    summary = exp.summarise(runs)
    gains = summary["phase_gains"]
    assert [g["side"] for g in gains] == [p["side"] for p in runs[0]["phases"]]
    for g in gains:
        i, k = g["index"], f"{g['side']}_reward"
        before = [(r["phases"][i - 1]["eval"] if i else r["initial_eval"])[k] for r in runs]
        after = [r["phases"][i]["eval"][k] for r in runs]
        assert g["before"] == pytest.approx(np.mean(before))
        assert g["gain"]["mean"] == pytest.approx(np.mean(after) - np.mean(before), abs=1e-9)
        assert math.isfinite(g["gain"]["ci95"])
        assert g["relative_gain"]["mean"] == pytest.approx(g["gain"]["mean"] / abs(g["before"]))
    exp.plot({"mode_switching": summary}, tmp_path / "s.png")
    assert (tmp_path / "s.png").stat().st_size > 10_000


def test_a_stopped_stackelberg_experiment_resumes_from_its_cached_schemes(
    alternating, tmp_path, monkeypatch
):
    """``jaxdt reproduce stackelberg`` stopped in its second scheme's batch: the rerun trains
    only that scheme and writes the whole result (the batches here are the fixture's runs)."""
    from jaxdt.experiments import stackelberg as exp

    calls = []

    def fake(cfg, keys):
        calls.append(cfg.scenario["jam_scheme"])
        if len(calls) == 2:
            raise KeyboardInterrupt  # the stop, inside the second batch
        return [dict(r) for r in alternating[:SEEDS]]

    monkeypatch.setattr(exp.sg, "train_stackelberg_batch", fake)
    with pytest.raises(KeyboardInterrupt):
        exp.run("stackelberg", out=str(tmp_path), quick=True, seeds=SEEDS)
    folder = exp.run("stackelberg", out=str(tmp_path), quick=True, seeds=SEEDS)
    assert calls == ["mode_switching", "no_jamming", "no_jamming"]
    data = json.loads((folder / "stackelberg_summary.json").read_text())
    assert set(data["schemes"]) == {"mode_switching", "no_jamming"} and data["wall_s"] > 0
    assert len(data["schemes"]["no_jamming"]["phase_gains"]) == 2 * TINY.phases
