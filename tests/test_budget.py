"""``jaxdt reproduce schemes-budget``: the budget configs, the paired claims per budget and across
budgets, and the result file, on synthetic evaluations (the training and evaluation it calls are
schemes' and claims', tested in test_schemes.py and test_convergence.py)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from jaxdt import cli
from jaxdt.experiments import budget, report, schemes

S = 8


def _eval(ms_shift: float, rng) -> dict:
    """Per-seed held-out values: FJ ~ 4 reward per slot, MS = FJ + ms_shift + noise (paired)."""
    fj = 4.0 + rng.normal(0.0, 1.0, S)
    ms = fj + ms_shift + rng.normal(0.0, 0.05, S)
    out = {}
    for s, r in (("mode_switching", ms), ("fixed_jamming", fj)):
        out[s] = {
            m: {"greedy": list(r * k), "sampled": list(r * k - 0.1)}
            for m, k in (("reward", 1.0), ("secure_throughput", 0.5), ("eavesdropped", 0.2))
        }
    return out


def test_budget_config_multiplies_only_the_twin_steps():
    base = schemes.base_config(size="medium")
    big = budget.budget_config(base, 3)
    assert big.twin_timesteps == 3 * base.twin_timesteps
    assert dataclasses.replace(big, twin_timesteps=base.twin_timesteps) == base
    assert budget.BUDGETS["medium"][0] == 1  # the schemes experiment's own budget comes first


def test_a_gap_that_closes_is_found_and_one_that_stays_is_not():
    rng = np.random.default_rng(0)
    lo, hi = _eval(-1.0, rng), _eval(0.0, rng)
    below = budget.gap_claims(lo, 1)
    assert [c["verdict"] for c in below] == ["contradicted", "contradicted"]
    level = budget.gap_claims(hi, 3)
    assert all(c["verdict"] == "undecided" for c in level)
    closing = budget.closing_claims({1: {"eval": lo}, 3: {"eval": hi}}, 1, 3)
    assert [c["verdict"] for c in closing] == ["reproduced", "reproduced"]
    assert closing[0]["diff_mean"] == pytest.approx(1.0, abs=0.1)
    same = budget.closing_claims({1: {"eval": lo}, 3: {"eval": lo}}, 1, 3)
    assert all(c["diff_mean"] == pytest.approx(0.0) for c in same)


def test_the_result_file_has_every_budget_and_its_claims(tmp_path, monkeypatch):
    rng = np.random.default_rng(1)
    seen = []

    def fake(cfg, seeds, size, cache_dir):
        seen.append((cfg.twin_timesteps, seeds, size, cache_dir.name))
        jam = {"greedy": np.full((seeds, 3), 0.5), "sampled": np.full((seeds, 3), 0.4)}
        return {
            "eval": _eval(-0.5 if not seen[1:] else 0.0, rng),
            "jamming": {s: schemes.jamming_summary(jam) for s in budget.PAIR},
            "wall_s": {"dt-slam": 1.0, "eval": 0.5},
            "twin_env_steps_per_run": cfg.rounds * cfg.twin_timesteps,
        }

    monkeypatch.setattr(budget, "train_and_evaluate", fake)
    argv = ["reproduce", "schemes-budget", "--size", "medium", "--seeds", str(S)]
    assert cli.main([*argv, "--out", str(tmp_path)]) == 0
    base = schemes.base_config(size="medium").twin_timesteps
    assert [x[0] for x in seen] == [base, 3 * base]
    assert {x[3] for x in seen} == {"schemes-budget-medium"}
    folder = tmp_path / "schemes-budget-medium"
    result = json.loads((folder / "schemes-budget.json").read_text())
    assert (folder / "schemes-budget.png").is_file()
    assert set(result["budgets"]) == {"1", "3"}
    for b in result["budgets"].values():
        assert set(b["methods"]) == set(budget.PAIR)
        for m in b["methods"].values():
            assert set(m["eval"]) == {"greedy", "sampled", "gap"}
            assert "secure_throughput" in m and "jamming_per_uav" in m
    assert len(result["claims"]) == 6  # 2 budgets x 2 modes, and the closing gap x 2 modes
    for key in ("commit", "versions", "config", "seeds", "wall_s"):
        assert key in result, key
    assert result["seeds"] == S
    # a diagnostic: docs/RESULTS.md shows a table per budget; the README's verdict table skips it
    text = report.render_experiment("schemes-budget-medium", result)
    assert "at 1x the twin budget" in text and "at 3x the twin budget" in text
    assert "gap at 3x" in text
    assert "schemes-budget" not in report.render_readme([("schemes-budget-medium", result)])
