"""One head at its mode at a time: ``PolicyAct`` with a set of heads, the evaluation's extra
metrics, and ``jaxdt reproduce heads`` on untrained policies (its training is the schemes
experiment's batch, tested in test_schemes.py)."""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdt
from jaxdt import evaluation
from jaxdt.experiments import claims as claims_lib
from jaxdt.experiments import heads, schemes
from jaxdt.rl import ppo
from jaxdt.rollout import PolicyAct


def _tiny():
    """The quick schemes run, on a smaller scenario and network (the test only evaluates)."""
    base = schemes.base_config(size="quick")
    ppo_cfg = {**base.ppo, "hidden_sizes": [16]}
    return dataclasses.replace(base, scenario={"num_gus": 6, "num_uavs": 2}, ppo=ppo_cfg)


@pytest.fixture(scope="module")
def policy():
    """A randomly initialised actor of the tiny learner, its head, an env and an observation."""
    base = _tiny()
    env, params = jaxdt.make("SecureUAV-v0", **{**base.scenario, "observation": "partial"})
    pcfg = base.twin_learner()
    net, _, head = ppo.make_actor_critic(pcfg, env, params)
    actor = ppo.make_train(pcfg, env, params).init(jax.random.PRNGKey(0)).train.params["actor"]
    obs, _ = env.reset(jax.random.PRNGKey(1), params)
    return base, env, params, net, head, actor, obs


def _greedy(heads_at_mode) -> dict:
    return {h: jnp.asarray(h in heads_at_mode) for h in heads.HEADS}


def test_headwise_act_takes_the_chosen_heads_modes_and_samples_the_rest(policy):
    *_, net, head, actor, obs = policy
    act = jax.jit(heads.HeadwiseAct(net, head))
    # a key where the random policy's sample differs from its mode in every head, so that
    # taking the wrong one of the two fails below
    for i in range(20):
        key = jax.random.PRNGKey(i)
        greedy = PolicyAct(net, head, True)(actor, obs, key)
        sampled = PolicyAct(net, head, False)(actor, obs, key)
        if all(not np.array_equal(greedy[h], sampled[h]) for h in heads.HEADS):
            break
    else:
        pytest.fail("no key whose sample differs from the mode in every head")
    assert set(greedy) == set(heads.HEADS)
    for name, at_mode in heads.modes().items():
        got = act((actor, _greedy(at_mode)), obs, key)
        for k in heads.HEADS:
            want = (greedy if k in at_mode else sampled)[k]
            # the move head is continuous: the jitted mode and draw round differently
            np.testing.assert_allclose(got[k], want, rtol=1e-4, atol=1e-6, err_msg=f"{name}: {k}")
    assert heads.modes()["assoc greedy"] == {"assoc"}
    assert heads.modes()["assoc sampled"] == set(heads.HEADS) - {"assoc"}


def test_the_evaluation_reports_the_metrics_asked_for(policy):
    _, env, params, net, head, actor, _ = policy
    acts = evaluation.make_acts(net, head)
    key = evaluation.heldout_key(0)
    default = evaluation.evaluate(env, params, acts, actor, key, episodes=2, episode_length=5)
    extra = evaluation.evaluate(
        env, params, acts, actor, key, episodes=2, episode_length=5, metrics=heads.METRICS
    )
    assert set(default["greedy"]) == set(evaluation.METRICS)
    assert set(extra["greedy"]) == set(extra["gap"]) == set(heads.METRICS)
    for m in evaluation.METRICS:  # the same episodes: the shared metrics are the same numbers
        np.testing.assert_allclose(extra["sampled"][m]["values"], default["sampled"][m]["values"])
    assert all(np.all(np.asarray(extra[m]["queued"]["values"]) >= 0) for m in ("greedy", "sampled"))


def test_the_experiment_evaluates_every_mode_on_the_protocols_episodes(
    policy, tmp_path, monkeypatch
):
    base = policy[0]
    seeds = [0, 1]
    variants = [{"jam_scheme": s} for s in schemes.SCHEMES for _ in seeds]
    runs = [s for _ in schemes.SCHEMES for s in seeds]
    pcfg = base.twin_learner()
    env, params = jaxdt.make("SecureUAV-v0", **{**base.scenario, "observation": "partial"})
    init = ppo.make_train(pcfg, env, params).init
    keys = jax.random.split(jax.random.PRNGKey(5), len(runs))
    actor = jax.vmap(lambda k: init(k).train.params["actor"])(keys)
    monkeypatch.setattr(heads, "trained", lambda *a: (actor, runs, variants))
    monkeypatch.setattr(schemes, "base_config", lambda quick=False, size=None: base)
    folder = heads.run(out=str(tmp_path), quick=True)
    data = json.loads((folder / "heads.json").read_text())
    assert data["experiment"] == "heads-quick" and data["seeds"] == 2
    names = data["modes"]
    assert names[:2] == ["sampled", "greedy"] and len(names) == 2 + 2 * len(heads.HEADS)
    # the protocol's own evaluation of the same policies: the same episodes, the same numbers
    ref = claims_lib.evaluate(base, pcfg, "partial", actor, runs, "quick", variants=variants)
    for i, s in enumerate(schemes.SCHEMES):
        entry = data["methods"][s]
        for mode in evaluation.MODES:
            got = entry["per_mode"][mode]["reward"]["values"]
            want = np.asarray(ref[mode]["reward"]["values"])[2 * i : 2 * i + 2]
            np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
            assert entry["eval"][mode]["mean"] == pytest.approx(np.mean(got))
        assert set(entry["per_mode"]) == set(names)
        for m in names:
            assert set(entry["per_mode"][m]) == set(heads.METRICS)
    # every head of every scheme, but the mode head, which only mode switching uses
    assert len(data["claims"]) == len(schemes.SCHEMES) * len(heads.HEADS) - 2
    c = data["claims"][0]
    assert c["a"] == "assoc greedy" and c["b"] == "sampled" and c["n"] == 2
    per = data["methods"]["mode_switching"]["per_mode"]
    diff = np.subtract(per["assoc greedy"]["reward"]["values"], per["sampled"]["reward"]["values"])
    assert c["diff_mean"] == pytest.approx(float(np.mean(diff)))
    assert (folder / "heads.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # docs/RESULTS.md's section: a table by action mode for each of report.MODE_METRICS
    from jaxdt.experiments import report

    text = report.render_experiment("heads-quick", data)
    for what in report.MODE_METRICS.values():
        assert f"Held-out {what} by action mode" in text, what
    mean = data["methods"]["fixed_jamming"]["per_mode"]["assoc greedy"]["reward"]["mean"]
    assert "| assoc greedy | " in text and report.num(mean) in text


def test_heads_is_a_diagnostic_with_sizes():
    from jaxdt import experiments
    from jaxdt.experiments import report

    assert "heads" in experiments.names() and experiments.SIZES["heads"][0] == "quick"
    assert "heads-medium".startswith(report.DIAGNOSTICS)
