"""The max-weight schedule (against a NumPy reference of the greedy matching), the env that
schedules by it (``association="max_weight"``), the served observation's layout it reads,
``MaxWeightAct`` and ``jaxdt reproduce max-weight`` on untrained policies (its training is the
association experiment's and ``schemes.train_and_evaluate``, tested in their files)."""

from __future__ import annotations

import dataclasses
import json

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdt
from jaxdt import evaluation, physics
from jaxdt.envs import actions, secure_uav
from jaxdt.envs.twin import TwinUAV
from jaxdt.experiments import association, maxweight, report, schemes
from jaxdt.experiments import claims as claims_lib
from jaxdt.rl import ppo
from jaxdt.rollout import PolicyAct


def _reference(rate, age, serving) -> np.ndarray:
    """Greedy max-weight matching, one pair at a time, in NumPy."""
    w = (np.asarray(age)[:, None] + actions.AGE_FLOOR) * rate * np.asarray(serving)[None, :]
    schedule = np.zeros(rate.shape[1], int)
    for _ in range(rate.shape[1]):
        q, z = np.unravel_index(np.argmax(w), w.shape)
        if w[q, z] <= 0:
            break
        schedule[z] = q + 1
        w[q, :] = 0.0
        w[:, z] = 0.0
    return schedule


def test_max_weight_schedule_by_hand():
    rate = np.array([[5.0, 1.0, 0.0], [1.0, 4.0, 0.0], [2.0, 2.0, 0.0], [0.0, 0.0, 0.0]])
    age = np.array([0.0, 3.0, 1.0, 9.0])  # GU 3 waits longest but no UAV reaches it
    # UAV 1 takes GU 1 (weight 12), UAV 0 then GU 2 (2 > GU 0's 0.005); UAV 2 jams: idle
    got = actions.max_weight_schedule(jnp.asarray(rate), jnp.asarray(age), jnp.array([1, 1, 0]))
    np.testing.assert_array_equal(got, [3, 2, 0])
    # a GU just served (age 0) is still taken, by rate, when nobody else is reachable
    got = actions.max_weight_schedule(jnp.asarray(rate[:1]), jnp.zeros(1), jnp.ones(3))
    np.testing.assert_array_equal(got, [1, 0, 0])


def test_max_weight_schedule_equals_the_reference_and_keeps_one_uav_per_gu():
    schedule = jax.jit(actions.max_weight_schedule)
    rng = np.random.default_rng(0)
    for _ in range(40):
        q, z = rng.integers(1, 9), rng.integers(1, 5)
        rate = rng.uniform(0, 3, (q, z)) * (rng.uniform(size=(q, z)) < 0.7)
        age = rng.integers(0, 20, q).astype(float)
        serving = (rng.uniform(size=z) < 0.7).astype(float)
        got = np.asarray(schedule(jnp.asarray(rate), jnp.asarray(age), jnp.asarray(serving)))
        np.testing.assert_array_equal(got, _reference(rate, age, serving))
        picked = got[got > 0]
        assert len(set(picked)) == len(picked)  # (1): a GU has at most one UAV
        assert np.all(got[serving == 0] == 0)  # (3): a jamming UAV collects nothing
        assert all(rate[g - 1, k] > 0 for k, g in enumerate(got) if g > 0)


def test_the_env_schedules_by_max_weight_and_the_twin_steps_the_same_transition():
    scen = {"num_gus": 6, "num_uavs": 3, "episode_length": 12}
    env, params = jaxdt.make("SecureUAV-v0", **scen, association="max_weight")
    by_hand, _ = jaxdt.make("SecureUAV-v0", **scen, association="schedule")
    assert set(env.action_space(params).spaces) == {"move", "mode", "next_hop"}
    assert set(env.action_mask(None, params)) == {"mode", "next_hop"}
    space = env.action_space(params)
    _, state = env.reset(jax.random.PRNGKey(0), params)
    transition, by_hand_transition = jax.jit(env.transition), jax.jit(by_hand.transition)
    served = set()
    for i in range(10):
        ka, ke = jax.random.split(jax.random.PRNGKey(i + 1))
        action = space.sample(ka)
        exo = env.sample_exogenous(ke, state, params)
        # outside the env (who jammed, the relay) an action decodes without associations
        assert not np.any(np.asarray(actions.decode(action, params).x))
        age = state.since_served / params.max_steps_in_episode
        rate = secure_uav.measured_rates(state, params)
        serving = actions.serving_uavs(action["mode"], params)
        schedule = actions.max_weight_schedule(rate, age, serving)
        # the env's own schedule is the one a schedule action would give by hand
        got, out, _ = transition(state, action, exo, params)
        want, _, _ = by_hand_transition(state, {**action, "schedule": schedule}, exo, params)
        chex.assert_trees_all_close(got, want, rtol=1e-6, atol=1e-6)
        served |= set(np.flatnonzero(np.asarray(out.collected).sum(axis=1) > 0))
        state = got
    assert len(served) > 3  # the ages move the schedule on: not the same GUs every slot
    # the twin inherits the transition, so it schedules by the same rule in every twin slot
    assert TwinUAV.transition is secure_uav.SecureUAV.transition


def _tiny():
    base = schemes.base_config(size="quick")
    ppo_cfg = {**base.ppo, "hidden_sizes": [16]}
    return dataclasses.replace(base, scenario={"num_gus": 6, "num_uavs": 2}, ppo=ppo_cfg)


@pytest.fixture(scope="module")
def served():
    """The tiny served-head config, its env, an untrained actor and a state a few slots in."""
    base = _tiny()
    cfg = association.head_config(base, maxweight.HEAD)
    env, params = jaxdt.make("SecureUAV-v0", **cfg.policy_scenario)
    pcfg = cfg.twin_learner()
    net, _, head = ppo.make_actor_critic(pcfg, env, params)
    actor = ppo.make_train(pcfg, env, params).init(jax.random.PRNGKey(0)).train.params["actor"]
    act = PolicyAct(net, head, False)
    obs, state = env.reset(jax.random.PRNGKey(1), params)
    for i in range(6):  # some GUs served, some waiting: ages that differ
        key = jax.random.PRNGKey(10 + i)
        obs, state, *_ = env.step(key, state, act(actor, obs, key), params)
    return base, cfg, env, params, net, head, actor, obs, state


def test_observed_reads_the_served_observation(served):
    _, cfg, env, params, *_, obs, state = served
    scen = cfg.scenario_config()
    assert obs.shape[-1] == maxweight.obs_size(scen.num_gus, scen.num_uavs)
    rate, age = maxweight.observed(obs, scen.num_gus, scen.num_uavs)
    np.testing.assert_allclose(age * params.max_steps_in_episode, state.since_served, atol=1e-5)
    assert np.ptp(np.asarray(state.since_served)) > 0  # the ages tell GUs apart
    p_gu, noise = physics.dbm_to_watt(params.gu_power_dbm), physics.dbm_to_watt(params.noise_dbm)
    want = physics.rate_mbps(p_gu * physics.db_to_linear(state.g2u_db), noise, params.bandwidth_hz)
    np.testing.assert_allclose(rate * params.rate_scale, want, rtol=1e-5, atol=1e-6)


def test_max_weight_act_replaces_only_the_schedule(served):
    *_, params, net, head, actor, obs, _ = served
    act = jax.jit(maxweight.MaxWeightAct(net, head, 6, 2))
    scheme = maxweight.Scheme(params.jam_scheme, params.fixed_jammer)
    key = jax.random.PRNGKey(3)
    for greedy in (False, True):
        want = PolicyAct(net, head, greedy)(actor, obs, key)
        plain = act((actor, False, greedy, scheme, params.uav_mask), obs, key)
        ruled = act((actor, True, greedy, scheme, params.uav_mask), obs, key)
        for k in want:
            np.testing.assert_allclose(plain[k], want[k], rtol=1e-4, atol=1e-6, err_msg=k)
            if k != "schedule":
                np.testing.assert_allclose(ruled[k], want[k], rtol=1e-4, atol=1e-6, err_msg=k)
        jam = np.asarray(actions.jamming_modes(want["mode"], params) * params.uav_mask)
        rate, age = maxweight.observed(obs, 6, 2)
        ref = _reference(np.asarray(rate), np.asarray(age), 1.0 - jam)
        np.testing.assert_array_equal(ruled["schedule"], ref)


def _random_actors(cfg, runs: int, seed: int):
    """Untrained actors [runs, ...] of ``cfg``'s learner and env (its policy's observation)."""
    pcfg = cfg.twin_learner()
    env, params = jaxdt.make("SecureUAV-v0", **cfg.policy_scenario)
    init = ppo.make_train(pcfg, env, params).init
    keys = jax.random.split(jax.random.PRNGKey(seed), runs)
    return jax.vmap(lambda k: init(k).train.params["actor"])(keys)


def test_the_experiment_evaluates_every_arm_on_the_protocols_episodes(
    served, tmp_path, monkeypatch
):
    base, cfg = served[:2]
    seeds = [0, 1]
    variants = [{"jam_scheme": s} for s in maxweight.PAIR for _ in seeds]
    runs = [s for _ in maxweight.PAIR for s in seeds]
    actor = _random_actors(cfg, len(runs), 5)
    faked = {}

    def train_and_evaluate(arm_cfg, n, size, cache, schemes, metrics):
        # stands in for the schemes experiment's function (tested in test_schemes.py): per-seed
        # numbers of its shape, which the study must carry through unchanged
        assert n == 2 and tuple(schemes) == maxweight.PAIR and size == "quick"
        arm = arm_cfg.scenario.get("association", "per_gu")
        if arm == "max_weight":  # a policy without an association head: it builds and acts
            pol = _random_actors(arm_cfg, 1, 7)
            env, params = jaxdt.make("SecureUAV-v0", **arm_cfg.policy_scenario)
            net, _, head = ppo.make_actor_critic(arm_cfg.twin_learner(), env, params)
            obs, _ = env.reset(jax.random.PRNGKey(0), params)
            one = jax.tree.map(lambda a: a[0], pol)
            action = PolicyAct(net, head, True)(one, obs, jax.random.PRNGKey(1))
            assert set(action) == {"move", "mode", "next_hop"}
        rng = np.random.default_rng(len(faked))
        per = {
            s: {
                m: {mode: rng.normal(size=n).tolist() for mode in evaluation.MODES} for m in metrics
            }
            for s in schemes
        }
        # who jams: [S, Z] fractions of a deployment's slots, per scheme and mode
        jam = {s: {mode: rng.uniform(size=(n, 2)) for mode in evaluation.MODES} for s in schemes}
        faked[arm] = (cache, per, jam)
        return {"eval": per, "jamming": jam, "wall_s": {"dt-slam": 1.0, "eval": 1.0}}

    monkeypatch.setattr(maxweight, "trained", lambda *a: (actor, runs, variants))
    monkeypatch.setattr(schemes, "train_and_evaluate", train_and_evaluate)
    monkeypatch.setattr(schemes, "base_config", lambda quick=False, size=None: base)
    folder = maxweight.run(out=str(tmp_path), quick=True)
    data = json.loads((folder / "max-weight.json").read_text())
    assert data["experiment"] == "max-weight-quick" and data["seeds"] == 2
    assert data["modes"] == list(maxweight.MODES)
    # the per-GU head from the association study's cache, the max-weight learner from its own
    assert set(faked) == {"per_gu", "max_weight"}
    assert faked["per_gu"][0].name == "association-quick"
    assert faked["max_weight"][0].name == "max-weight-quick"
    want_methods = {maxweight.label(s, a) for s in maxweight.PAIR for a in maxweight.ARMS}
    assert set(data["methods"]) == want_methods
    ref = claims_lib.evaluate(
        cfg, cfg.twin_learner(), "served", actor, runs, "quick", variants=variants
    )
    for i, s in enumerate(maxweight.PAIR):
        per = data["methods"][maxweight.label(s, maxweight.HEAD)]["per_mode"]
        assert list(per) == data["modes"]
        for mode in evaluation.MODES:  # the protocol's two modes: its episodes, its numbers
            got = per[mode]["reward"]["values"]
            want = np.asarray(ref[mode]["reward"]["values"])[2 * i : 2 * i + 2]
            np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
        for m in data["modes"]:
            assert set(per[m]) == set(maxweight.METRICS)
            assert all(np.isfinite(per[m]["reward"]["values"]))
        mw = data["methods"][maxweight.label(s, "max_weight")]
        got = mw["per_mode"]["greedy"]["reward"]["values"]
        assert got == faked["max_weight"][1][s]["reward"]["greedy"]
        assert set(mw["per_mode"]) == set(evaluation.MODES)
        # the trained arms carry their deployments' per-UAV jamming (the served one has none here)
        for arm in ("per_gu", "max_weight"):
            jam = data["methods"][maxweight.label(s, arm)]["jamming_per_uav"]
            for mode in evaluation.MODES:
                want = faked[arm][2][s][mode]
                np.testing.assert_allclose(jam[mode]["values"], want)
                np.testing.assert_allclose(jam[mode]["per_uav"], want.mean(0))
        assert "jamming_per_uav" not in data["methods"][maxweight.label(s, maxweight.HEAD)]
    assert len(data["claims"]) == 6 * len(maxweight.PAIR) + 2
    c = data["claims"][0]
    sv = data["methods"][maxweight.label("mode_switching", maxweight.HEAD)]["per_mode"]
    diff = np.subtract(
        sv["max-weight, rest greedy"]["reward"]["values"], sv["sampled"]["reward"]["values"]
    )
    assert c["a"] == "mode_switching@served max-weight, rest greedy"
    assert c["diff_mean"] == pytest.approx(float(np.mean(diff)))
    # the trained arms' claims pair the faked per-seed numbers of the right arms
    c = data["claims"][3]
    assert c["a"] == "mode_switching@max_weight greedy" and c["b"] == "mode_switching@per_gu greedy"
    mw, pg = (faked[a][1]["mode_switching"]["reward"]["greedy"] for a in ("max_weight", "per_gu"))
    assert c["diff_mean"] == pytest.approx(float(np.mean(np.subtract(mw, pg))))
    assert (folder / "max-weight.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = report.render_experiment("max-weight-quick", data)
    assert "| max-weight, rest greedy | " in text
    assert "max-weight-medium".startswith(report.DIAGNOSTICS)
