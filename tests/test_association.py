"""The association experiment: the per-GU head, the schedule head and the schedule head that
observes the service age, under MS and FJ. Its
training and evaluation are ``schemes.train_and_evaluate`` (run for real in test_schemes.py;
the schedule head's decoding and masks in test_env.py); here it is replaced by made-up per-seed
numbers with a known structure, so the test checks what this module adds: one batch per head
with that head in its scenario, the labels, the pairing and the direction of every claim."""

from __future__ import annotations

import json

import numpy as np
import pytest

from jaxdt import evaluation
from jaxdt.experiments import association, schemes

SEEDS = 8


def _head(scenario: dict) -> str:
    if scenario.get("observation") == "served":
        return "served"
    return scenario["association"]


def _fake(monkeypatch, schedule_offset: float, served_offset: float = 0.5):
    """schemes.train_and_evaluate replaced: reward = seed effect (shared: paired) + scheme +
    head; the per-GU head's greedy policy collapses (-3), the schedule head's halfway (-1), the
    one observing the service age not at all."""
    calls = []
    world = np.random.default_rng(0).normal(0.0, 1.0, SEEDS)
    noise = np.random.default_rng(1)
    scheme_offset = {"mode_switching": 0.5, "fixed_jamming": 0.0}

    def train_and_evaluate(cfg, seeds, size, cache_dir, schemes=schemes.SCHEMES, metrics=()):
        head = _head(cfg.scenario)
        calls.append((head, seeds, size, tuple(schemes)))
        assert tuple(metrics) == association.METRICS
        ev, jam = {}, {}
        for s in schemes:
            offset = {"per_gu": 0.0, "schedule": schedule_offset}.get(
                head, schedule_offset + served_offset
            )
            base = world + scheme_offset[s] + offset
            greedy = {"per_gu": -3.0, "schedule": -1.0, "served": 0.0}[head]
            collapse = {"greedy": greedy, "sampled": 0.0}
            ev[s] = {
                m: {
                    mode: (base + collapse[mode] + noise.normal(0, 0.05, seeds)).tolist()
                    for mode in evaluation.MODES
                }
                for m in association.METRICS
            }
            jam[s] = {mode: np.full((seeds, 3), 0.3) for mode in evaluation.MODES}
        return {"seeds": list(range(seeds)), "eval": ev, "jamming": jam, "wall_s": {"dt-slam": 1.0}}

    monkeypatch.setattr(schemes, "train_and_evaluate", train_and_evaluate)
    return calls


def test_one_batch_per_head_and_the_claims_follow_the_data(monkeypatch, tmp_path):
    calls = _fake(monkeypatch, schedule_offset=1.0)
    folder = association.run(out=str(tmp_path), size="medium", seeds=SEEDS)
    heads = ("per_gu", "schedule", "served")
    assert calls == [(h, SEEDS, "medium", association.PAIR) for h in heads]
    data = json.loads((folder / "association.json").read_text())
    assert (folder / "association.png").stat().st_size > 0
    for key in ("commit", "versions", "config", "seeds", "wall_s", "methods", "claims"):
        assert key in data, key
    assert set(data["methods"]) == {
        association.label(s, h) for s in association.PAIR for h in heads
    }
    assert data["config"]["heads"]["schedule"]["association"] == "schedule"
    assert data["config"]["heads"]["served"] == {"association": "schedule", "observation": "served"}
    claims = data["claims"]
    # per head pair and scheme: two modes + the gap; MS vs FJ under both schedule heads, 2 modes
    assert len(claims) == 2 * 2 * 3 + 2 * 2
    by_text = {c["claim"]: c for c in claims}
    # schedule above per-GU: +1 sampled, +3 greedy (the per-GU greedy collapse), paired
    ms_greedy = by_text["MS: schedule head above per-GU head (greedy)"]
    assert ms_greedy["diff_mean"] == pytest.approx(3.0, abs=0.1) and ms_greedy["n"] == SEEDS
    assert by_text["FJ: schedule head above per-GU head (sampled)"]["diff_mean"] == pytest.approx(
        1.0, abs=0.1
    )
    gap = by_text["FJ: with the schedule head, the greedy policy loses less to the sampled one"]
    assert gap["diff_mean"] == pytest.approx(2.0, abs=0.1)
    # the service age: +0.5 sampled, +1.5 greedy over the schedule head
    served = by_text["MS: schedule + age above schedule head (greedy)"]
    assert served["diff_mean"] == pytest.approx(1.5, abs=0.1)
    gap = by_text["MS: with the service age, the greedy policy loses less to the sampled one"]
    assert gap["diff_mean"] == pytest.approx(1.0, abs=0.1)
    ms_fj = by_text["schedule head: mode switching above fixed jamming (sampled)"]
    assert ms_fj["diff_mean"] == pytest.approx(0.5, abs=0.1)
    assert by_text["schedule + age: mode switching above fixed jamming (greedy)"][
        "diff_mean"
    ] == pytest.approx(0.5, abs=0.1)
    # the seed effect cancels in the pairing: every CI is narrow, every verdict decided
    assert all(c["verdict"] == "reproduced" for c in claims), [c["verdict"] for c in claims]


def test_a_worse_schedule_head_is_contradicted(monkeypatch, tmp_path):
    _fake(monkeypatch, schedule_offset=-1.0)
    folder = association.run(out=str(tmp_path), size="medium", seeds=SEEDS)
    claims = json.loads((folder / "association.json").read_text())["claims"]
    sampled = [c for c in claims if "above per-GU head (sampled)" in c["claim"]]
    assert len(sampled) == 2 and all(c["verdict"] == "contradicted" for c in sampled)
