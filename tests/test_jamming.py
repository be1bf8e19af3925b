"""The jamming-power experiment: DT-RPPO under every (jamming scheme, power) and no jamming,
x seeds, in one batch; held-out evaluation with the UAVs jamming per slot; the paper's claims
about jamming power as paired differences (the CI-sized run, and the claims on made-up data)."""

from __future__ import annotations

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdt
from jaxdt import evaluation, stats
from jaxdt.experiments import jamming


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("jamming")
    folder = jamming.run(out=str(out), size="quick")
    return folder, json.loads((folder / "jamming-power.json").read_text())


def test_every_scheme_and_power_is_evaluated_held_out_on_the_same_seeds(result):
    folder, data = result
    for key in ("commit", "versions", "config", "seeds", "wall_s", "methods", "claims"):
        assert key in data, key
    assert (folder / "jamming-power.png").stat().st_size > 0
    powers = jamming.POWERS["quick"]
    assert data["powers_dbm"] == list(powers) and data["seeds"] == 2
    labels = [jamming.label(s, p) for s in jamming.JAMMING for p in powers] + ["no_jamming"]
    assert list(data["methods"]) == labels
    for lab, entry in data["methods"].items():
        assert entry["per_seed"]["seeds"] == [0, 1], lab
        for metric in ("eval", *(m for m in jamming.METRICS if m != "throughput")):
            for mode in evaluation.MODES:
                assert math.isfinite(entry[metric][mode]["mean"]), (lab, metric, mode)
    # who jams, held out: one fixed jammer in every slot, none without jamming, 0-3 switching
    for mode in evaluation.MODES:
        for p in powers:
            fixed = data["methods"][jamming.label("fixed_jamming", p)]["jamming"][mode]
            assert fixed == {"mean": 1.0, "ci95": 0.0}
            ms = data["methods"][jamming.label("mode_switching", p)]["jamming"][mode]["mean"]
            assert 0.0 <= ms <= 3.0
        assert data["methods"]["no_jamming"]["jamming"][mode]["mean"] == 0.0


def test_the_claims_are_paired_differences_of_the_evaluated_runs(result):
    _, data = result
    claims = data["claims"]
    assert len(claims) == 10  # 5 claims, greedy and sampled
    for c in claims:
        assert set(c) >= set(stats.CLAIM_KEYS) and c["n"] == 2
        assert c["verdict"] in stats.VERDICTS
    ea = next(c for c in claims if c["a"] == "fixed_jamming@30dBm" and "greedy" in c["metric"])
    hi = data["methods"]["fixed_jamming@30dBm"]["eavesdropped"]["greedy"]["mean"]
    lo = data["methods"]["fixed_jamming@18dBm"]["eavesdropped"]["greedy"]["mean"]
    assert ea["b"] == "fixed_jamming@18dBm" and ea["direction"] == -1
    assert ea["diff_mean"] == pytest.approx(hi - lo)
    assert all(
        d["verdict"] in ("ci includes 0", "ci excludes 0") for d in data["other_differences"]
    )
    assert len(data["other_differences"]) == 2


def _made_up(ea_slope: float, seeds: int = 16) -> dict:
    """An evaluation whose fixed-jamming EA throughput changes by ``ea_slope`` per dBm, with
    seed noise: every other metric flat."""
    rng = np.random.default_rng(0)
    world = rng.normal(0.0, 1.0, seeds)  # a seed's world, shared by every run: paired
    powers = jamming.POWERS["medium"]
    ev = {}
    for v in jamming.variants(powers):
        lab = jamming.label(v["jam_scheme"], v.get("jamming_power_dbm"))
        p = v.get("jamming_power_dbm", powers[0])
        ea = 2.0 + world + ea_slope * (p - powers[0]) + rng.normal(0.0, 0.05, seeds)
        flat = {mode: (world + 1.0).tolist() for mode in evaluation.MODES}
        ev[lab] = {m: flat for m in jamming.METRICS}
        ev[lab]["eavesdropped"] = {mode: ea.tolist() for mode in evaluation.MODES}
    return ev


@pytest.mark.parametrize("slope, verdict", [(-0.1, "reproduced"), (+0.1, "contradicted")])
def test_the_ea_claim_follows_the_direction_of_the_data(slope, verdict):
    claims, _ = jamming.claims(_made_up(slope), jamming.POWERS["medium"])
    ea = [c for c in claims if c["claim"].startswith("fixed jamming: EA-UAV throughput falls")]
    assert len(ea) == 2 and {c["verdict"] for c in ea} == {verdict}


def test_the_env_reports_how_many_uavs_jam():
    env, params = jaxdt.make("SecureUAV-v0", num_gus=6, num_uavs=3)
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    action = env.action_space(params).sample(jax.random.PRNGKey(1))
    action["mode"] = jnp.array([1, 0, 1])  # UAVs 1 and 3 choose jamming
    expect = {"mode_switching": 2.0, "fixed_jamming": 1.0, "no_jamming": 0.0}
    for scheme, n in expect.items():
        p = jaxdt.make("SecureUAV-v0", num_gus=6, num_uavs=3, jam_scheme=scheme)[1]
        *_, info = env.step(jax.random.PRNGKey(2), state, action, p)
        assert float(info["jamming"]) == n, scheme
