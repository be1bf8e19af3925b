"""benchmarks/replication.py: a rerun against a committed result file, number by number, seed by
seed and claim by claim (what docs/RESULTS.md's "Reproducibility across machines" is read from)."""

import copy
import json
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))

import replication  # noqa: E402

RESULT = {
    "commit": "a" * 40,
    "machine": {"cpu": "one"},
    "wall_s": 10.0,
    "config": {"rounds": 5, "ppo": {"hidden_sizes": [128, 128]}},
    "methods": {
        "dt-rppo": {
            "eval": {"greedy": {"mean": 1.0, "ci95": 0.2}},
            "per_seed": {"seeds": [0, 1], "greedy": [0.9, 1.1], "sampled": [0.8, 1.2]},
        },
        "ideal-ppo": {"per_seed": {"seeds": [0, 1], "greedy": [0.1, 0.2], "sampled": [0.3, 0.4]}},
    },
    "claims": [
        {"claim": "c", "diff_mean": 0.5, "diff_ci95": 0.3, "p_value": 0.01, "verdict": "reproduced"}
    ],
}


def test_an_identical_rerun_on_another_machine_equals_every_number():
    rerun = copy.deepcopy(RESULT) | {"commit": "b" * 40, "machine": {"cpu": "two"}, "wall_s": 99}
    r = replication.compare(RESULT, rerun)
    # config (2 numbers), provenance and wall times are not counted; seeds are
    assert r["numbers"] == r["equal"] == 17 and r["config_differences"] == []
    assert r["same_verdicts"] == 1 and r["machine"] == {"cpu": "two"}
    assert r["per_seed_max_abs_diff"]["dt-rppo"] == {"greedy": 0.0, "sampled": 0.0}


def test_a_rerun_that_moved_is_counted_seed_by_seed_and_claim_by_claim(tmp_path, monkeypatch):
    rerun = copy.deepcopy(RESULT)
    rerun["methods"]["dt-rppo"]["per_seed"]["greedy"] = [0.9, 1.6]
    rerun["claims"][0] |= {"diff_mean": 0.1, "p_value": 0.4, "verdict": "undecided"}
    rerun["config"]["association"] = "per_gu"  # a later commit's new key, at its default
    r = replication.compare(RESULT, rerun)
    assert r["equal"] == r["numbers"] - 3 and r["config_differences"] == ["/association"]
    assert abs(r["per_seed_max_abs_diff"]["dt-rppo"]["greedy"] - 0.5) < 1e-12
    assert r["per_seed_max_abs_diff"]["ideal-ppo"] == {"greedy": 0.0, "sampled": 0.0}
    assert r["same_verdicts"] == 0 and r["claims"][0]["rerun"]["verdict"] == "undecided"
    # the script: its JSON and figure, from files
    monkeypatch.setattr(replication, "OUT", tmp_path)
    (tmp_path / "a.json").write_text(json.dumps(RESULT))
    (tmp_path / "b.json").write_text(json.dumps(rerun))
    argv = [str(tmp_path / "a.json"), "--rerun", f"moved={tmp_path / 'b.json'}", "--name", "t"]
    assert replication.main(argv) == 0
    out = json.loads((tmp_path / "replication_t.json").read_text())
    assert out["reruns"]["moved"] == json.loads(json.dumps(r))
    assert (tmp_path / "replication_t.png").stat().st_size > 0


def test_a_file_without_per_seed_evaluations_is_compared_by_its_claims(tmp_path, monkeypatch):
    """The twin experiment's file has claims and per-round errors but no held-out evaluations:
    its figure is the claims panel alone."""
    twin = {k: v for k, v in RESULT.items() if k != "methods"} | {"errors": [[1.0, 2.0]]}
    moved = copy.deepcopy(twin) | {"errors": [[1.0, 2.5]]}
    r = replication.compare(twin, moved)
    assert (r["numbers"], r["equal"], r["per_seed_max_abs_diff"]) == (5, 4, {})
    assert replication._modes(twin) == []
    fig = replication.plot(twin, {"moved": moved}, "twin")
    assert len(fig.axes) == 1 and fig.axes[0].get_title() == "twin: moved, claims"


def test_a_file_without_claims_is_compared_gain_by_gain():
    """The Stackelberg files state no claims: each phase's paired gain is compared, up, down or
    undecided by whether its CI excludes zero."""
    run = {
        "commit": "a" * 40,
        "schemes": {
            "ms": {
                "phase_gains": [
                    {"index": 0, "gain": {"mean": 0.5, "ci95": 0.1}},
                    {"index": 1, "gain": {"mean": -0.05, "ci95": 0.1}},
                ],
                "equilibrium": {"leader": {"gain": {"mean": -0.4, "ci95": 0.2}}},
            }
        },
    }
    moved = copy.deepcopy(run)
    moved["schemes"]["ms"]["phase_gains"][1]["gain"] = {"mean": 0.3, "ci95": 0.1}  # now up
    r = replication.compare(run, moved)
    signs = {g["gain"]: (g["committed"]["sign"], g["rerun"]["sign"]) for g in r["gains"]}
    assert signs == {
        "/schemes/ms/phase_gains[0]": (1, 1),
        "/schemes/ms/phase_gains[1]": (0, 1),
        "/schemes/ms/equilibrium/leader": (-1, -1),
    }
    assert r["same_gain_signs"] == 2 and r["claims"] == [] and r["equal"] == r["numbers"] - 1
    fig = replication.plot(run, {"moved": moved}, "stackelberg")
    (ax,) = fig.axes
    assert ax.get_title() == "stackelberg: moved, gains" and len(ax.get_yticks()) == 3


def test_the_summary_takes_one_rerun_per_committed_file_and_counts_by_seeds(tmp_path):
    import replication_summary

    (tmp_path / "docs" / "results").mkdir(parents=True)
    for name, seeds in (("a", 16), ("b", 8)):
        (tmp_path / "docs" / "results" / f"{name}.json").write_text(json.dumps({"seeds": seeds}))
    moved = copy.deepcopy(RESULT)
    moved["claims"][0] |= {"p_value": 0.2, "verdict": "undecided"}
    for name, rerun in (("a", RESULT), ("b", moved)):
        comparison = {
            "committed": {"path": f"docs/results/{name}.json"},
            "reruns": {"x": replication.compare(RESULT, rerun), "y": {}},
        }
        (tmp_path / f"replication_{name}.json").write_text(json.dumps(comparison))
    # a comparison of two reruns is not a committed file's
    (tmp_path / "replication_c.json").write_text(
        json.dumps({"committed": {"path": "benchmarks/x.json"}, "reruns": {"x": {}}})
    )
    table = replication_summary.rows("x", out=tmp_path, root=tmp_path)
    assert [(r["experiment"], r["seeds"], r["same_verdicts"]) for r in table] == [
        ("a", 16, 1),
        ("b", 8, 0),
    ]
    assert table[1]["moved"][0]["rerun"] == {"p_value": 0.2, "verdict": "undecided"}
    assert replication_summary.by_seeds(table) == {
        "16": {"claims": 1, "same_verdicts": 1, "moved_near": 0},
        "8": {"claims": 1, "same_verdicts": 0, "moved_near": 1},  # 0.01 -> 0.2: near the line
    }
    assert "| b | 8 | 16 of 17 | 0 of 1 | 0.010 → 0.200 |" in replication_summary.markdown(table)
    # both committed claims had p = 0.01: the band from 0.01 to 0.05, one of two stood
    bands = replication_summary.by_p(table)
    assert bands["0.01–0.05"] == {"claims": 2, "same_verdicts": 1}
    assert sum(b["claims"] for b in bands.values()) == 2
