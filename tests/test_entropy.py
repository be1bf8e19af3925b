"""The entropy experiment: the schedule head's DT-RPPO at three entropy coefficients, under MS
and FJ. Its training and evaluation are ``schemes.train_and_evaluate`` (run for real in
test_schemes.py, which also checks the twin entropy it records); here it is replaced by made-up
per-seed numbers with a known structure, so the test checks what this module adds: one batch per
coefficient with that coefficient in its learner, the labels, the pairing and the direction of
every claim."""

from __future__ import annotations

import json

import numpy as np

from jaxdt import evaluation
from jaxdt.experiments import entropy, schemes

SEEDS = 8
ROUNDS = 5


def _fake(monkeypatch):
    """schemes.train_and_evaluate replaced: reward = seed effect (shared: paired) + scheme; the
    greedy policy collapses by 4 x the coefficient's share of the default (none: 0, default: -1,
    x10: -10 ... scaled), the final entropy grows with the coefficient."""
    calls = []
    world = np.random.default_rng(0).normal(0.0, 1.0, SEEDS)
    noise = np.random.default_rng(1)
    scheme_offset = {"mode_switching": 0.5, "fixed_jamming": 0.0}
    collapse = {0.0: 0.0, 0.003: -2.0, 0.03: -4.0}
    final_entropy = {0.0: 20.0, 0.003: 30.0, 0.03: 45.0}

    def train_and_evaluate(cfg, seeds, size, cache_dir, schemes=schemes.SCHEMES, metrics=()):
        ent = cfg.twin_learner().ent_coef
        calls.append((ent, cfg.scenario["association"], seeds, size, tuple(schemes)))
        assert tuple(metrics) == entropy.METRICS
        ev, jam, ent_hist = {}, {}, {}
        for s in schemes:
            base = world + scheme_offset[s]
            shift = {"greedy": collapse[ent], "sampled": 0.0}
            ev[s] = {
                m: {
                    mode: (base + shift[mode] + noise.normal(0, 0.05, seeds)).tolist()
                    for mode in evaluation.MODES
                }
                for m in entropy.METRICS
            }
            jam[s] = {mode: np.full((seeds, 3), 0.3) for mode in evaluation.MODES}
            h = np.linspace(60.0, final_entropy[ent], ROUNDS)[None] + noise.normal(
                0, 0.1, (seeds, ROUNDS)
            )
            ent_hist[s] = h.tolist()
        return {
            "seeds": list(range(seeds)),
            "eval": ev,
            "jamming": jam,
            "entropy": ent_hist,
            "wall_s": {"dt-slam": 1.0},
        }

    monkeypatch.setattr(schemes, "train_and_evaluate", train_and_evaluate)
    return calls


def test_one_batch_per_coefficient_and_the_claims_follow_the_data(monkeypatch, tmp_path):
    calls = _fake(monkeypatch)
    folder = entropy.run(out=str(tmp_path), size="medium", seeds=SEEDS)
    assert calls == [
        (ent, "schedule", SEEDS, "medium", entropy.PAIR) for ent in entropy.ARMS.values()
    ]
    data = json.loads((folder / "entropy.json").read_text())
    assert (folder / "entropy.png").stat().st_size > 0
    for key in ("commit", "versions", "config", "seeds", "wall_s", "methods", "claims"):
        assert key in data, key
    assert data["config"]["arms"] == entropy.ARMS
    assert data["config"]["head"]["association"] == "schedule"
    assert set(data["methods"]) == {entropy.label(s, a) for s in entropy.PAIR for a in entropy.ARMS}
    m = data["methods"][entropy.label("fixed_jamming", "x10")]
    assert m["entropy"]["final"]["mean"] > 40 and len(m["entropy"]["per_round"]) == SEEDS
    by_text = {c["claim"]: c for c in data["claims"]}
    # per contrast and scheme: entropy, greedy, sampled, gap; MS vs FJ without the bonus x 2
    assert len(data["claims"]) == 2 * 2 * 4 + 2
    none = "no entropy bonus against the default bonus"
    more = "10x the bonus against the default bonus"
    c = by_text[f"FJ: {none}, the policy's final entropy lower"]
    assert c["diff_mean"] < -9 and c["verdict"] == "reproduced" and c["n"] == SEEDS
    c = by_text[f"MS: {none}, the greedy policy better"]
    assert abs(c["diff_mean"] - 2.0) < 0.2 and c["verdict"] == "reproduced"
    c = by_text[f"MS: {none}, the sampled policy better"]
    assert abs(c["diff_mean"]) < 0.2 and c["verdict"] == "undecided"
    c = by_text[f"FJ: {none}, the greedy policy loses less to the sampled one"]
    assert abs(c["diff_mean"] - 2.0) < 0.2 and c["verdict"] == "reproduced"
    # ten times the bonus: the hypotheses point the other way, and the data agree
    c = by_text[f"MS: {more}, the greedy policy loses more to the sampled one"]
    assert abs(c["diff_mean"] + 2.0) < 0.2 and c["verdict"] == "reproduced"
    c = by_text[f"FJ: {more}, the policy's final entropy higher"]
    assert c["diff_mean"] > 10 and c["verdict"] == "reproduced"
    # MS is 0.5 above FJ in every mode: the paper's ordering, decided
    c = by_text["no entropy bonus: mode switching above fixed jamming (greedy)"]
    assert abs(c["diff_mean"] - 0.5) < 0.1 and c["verdict"] == "reproduced"


def test_the_default_arm_is_the_learner_as_it_is():
    base = schemes.base_config(size="medium")
    for arm, ent in entropy.ARMS.items():
        cfg = entropy.arm_config(base, arm)
        assert cfg.twin_learner().ent_coef == ent
        assert cfg.scenario["association"] == "schedule"
        # nothing else of the learner moves
        rest = {k: v for k, v in vars(cfg.twin_learner()).items() if k != "ent_coef"}
        default = entropy.arm_config(base, "default").twin_learner()
        assert rest == {k: v for k, v in vars(default).items() if k != "ent_coef"}
