"""The jamming-schemes experiment: one batched DT-RPPO training of every scheme x seed, held-out
evaluation, and the paper's scheme claims as paired differences (the CI-sized run)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from jaxdt import evaluation, stats
from jaxdt.experiments import schemes


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    out = tmp_path_factory.mktemp("schemes")
    return {n: schemes.run(n, out=str(out), quick=True) for n in schemes.SCHEMES_FIGURES}, out


def _load(folder, name):
    return json.loads((folder / f"{name}.json").read_text())


def test_every_scheme_is_evaluated_held_out_and_paired(folders):
    f, _ = folders
    data = _load(f["schemes"], "schemes")
    for key in ("commit", "versions", "config", "seeds", "wall_s", "methods", "claims"):
        assert key in data, key
    assert data["seeds"] == 2 and data["eval_metric"] == "reward"
    assert set(data["methods"]) == set(schemes.SCHEMES)
    for s, entry in data["methods"].items():
        assert entry["per_seed"]["seeds"] == [0, 1]
        for mode in evaluation.MODES:
            assert len(entry["per_seed"][mode]) == 2
            assert math.isfinite(entry["eval"][mode]["mean"]), (s, mode)
            assert math.isfinite(entry["eavesdropped"][mode]["mean"]), (s, mode)
        assert len(entry["figure"]["cumulative_average_reward"]) == schemes.SLOTS["quick"]
    # without a jammer no UAV-slot jams; under fixed jamming one UAV jams every slot
    assert data["methods"]["no_jamming"]["jamming_fraction_figure"] == 0.0
    assert data["methods"]["fixed_jamming"]["jamming_fraction_figure"] > 0.0
    for mode in evaluation.MODES:
        fixed = data["methods"]["fixed_jamming"]["jamming_per_uav"][mode]
        assert fixed["per_uav_sorted"] == [1.0, 0.0, 0.0]  # one fixed jammer, every slot
        assert fixed["uavs_jamming_per_slot"] == 1.0
        assert data["methods"]["no_jamming"]["jamming_per_uav"][mode]["uavs_jamming_per_slot"] == 0
        ms = np.asarray(data["methods"]["mode_switching"]["jamming_per_uav"][mode]["values"])
        assert ms.shape == (2, 3) and ((ms >= 0) & (ms <= 1)).all()


def test_claims_pair_mode_switching_with_each_other_scheme(folders):
    f, _ = folders
    data = _load(f["schemes"], "schemes")
    claims = data["claims"]
    assert len(claims) == 6
    assert {(c["a"], c["b"]) for c in claims} == {
        ("mode_switching", "fixed_jamming"),
        ("mode_switching", "no_jamming"),
    }
    for c in claims:
        assert set(c) >= set(stats.CLAIM_KEYS) and c["n"] == 2
        assert c["verdict"] in stats.VERDICTS
    ea = [c for c in claims if c["metric"].startswith("eavesdropped")]
    assert len(ea) == 2 and {c["direction"] for c in ea} == {-1}
    ms = data["methods"]["mode_switching"]["eavesdropped"]["greedy"]["mean"]
    nj = data["methods"]["no_jamming"]["eavesdropped"]["greedy"]["mean"]
    greedy_ea = next(c for c in ea if "greedy" in c["metric"])
    assert greedy_ea["diff_mean"] == pytest.approx(ms - nj)
    assert [d["a"] for d in data["other_differences"]] == ["fixed_jamming"] * 2


def test_the_three_figures_share_one_training(folders):
    f, out = folders
    walls = [_load(f[n], n)["wall_s_by_part"]["dt-slam"] for n in schemes.SCHEMES_FIGURES]
    assert walls[0] == walls[1] == walls[2]
    assert set(_load(f["uav-throughput"], "uav-throughput")["methods"]) == {
        "mode_switching",
        "no_jamming",
    }
    for n in schemes.SCHEMES_FIGURES:
        assert (f[n] / f"{n}.png").stat().st_size > 10_000
    # the batch checkpointed under the experiment's cache: a new process resumes it
    assert list((out / ".cache" / "schemes-quick").glob("slam-*"))
    # the twin policy's entropy after every round, per scheme and seed (the entropy study's)
    (trained,) = [v for k, v in schemes._RUNS.items() if k[2] == "quick" and len(k[3]) == 3]
    ent = np.asarray(trained["entropy"]["mode_switching"])
    assert ent.shape == (2, schemes.base_config(size="quick").rounds) and (ent > 0).all()


def _ev(ms, fj, nj, ea_ms, ea_nj):
    def entry(reward, ea):
        return {
            "reward": {m: list(reward) for m in evaluation.MODES},
            "eavesdropped": {m: list(ea) for m in evaluation.MODES},
        }

    return {
        "mode_switching": entry(ms, ea_ms),
        "fixed_jamming": entry(fj, ea_nj),
        "no_jamming": entry(nj, ea_nj),
    }


def test_claim_verdicts_follow_the_paired_differences():
    rng = np.random.default_rng(0)
    base = rng.normal(4.0, 1.0, 16)
    ev = _ev(base + 0.5, base, base - 0.2, base * 0 + 2.0 + rng.normal(0, 0.1, 16), base * 0 + 3.0)
    verdicts = {(c["b"], c["metric"].split()[0]): c["verdict"] for c in schemes.claims(ev)}
    assert set(verdicts.values()) == {"reproduced"}
    flipped = _ev(base - 0.5, base, base + 0.5, base * 0 + 3.5, base * 0 + 3.0)
    assert {c["verdict"] for c in schemes.claims(flipped)} == {"contradicted"}
    noise = rng.normal(0.0, 0.1, 16)
    same = schemes.comparable(_ev(base, base + noise - noise.mean(), base, base, base))
    assert {d["verdict"] for d in same} == {"ci includes 0"}
    apart = schemes.comparable(_ev(base, base + 1.0 + noise, base, base, base))
    assert {d["verdict"] for d in apart} == {"ci excludes 0"}


def test_reproduce_takes_a_named_size(monkeypatch, capsys, tmp_path):
    from jaxdt import cli
    from jaxdt.experiments import stackelberg

    seen = []
    fake = lambda name, out, seeds, size, **kw: seen.append((name, size, kw)) or tmp_path  # noqa: E731
    monkeypatch.setattr(schemes, "run", fake)
    monkeypatch.setattr(stackelberg, "run", fake)
    assert cli.main(["reproduce", "schemes", "--size", "medium", "--out", str(tmp_path)]) == 0
    assert cli.main(["reproduce", "stackelberg", "--size", "long", "--out", str(tmp_path)]) == 0
    assert seen == [("schemes", "medium", {}), ("stackelberg", "long", {})]
    capsys.readouterr()
    for argv in (
        ["reproduce", "schemes", "--size", "long"],
        ["reproduce", "num-gus", "--size", "long"],
        ["reproduce", "schemes", "--quick", "--size", "medium"],
    ):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--size" in err[0] and "Traceback" not in err[0], err
