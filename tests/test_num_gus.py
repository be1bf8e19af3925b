"""The num-gus experiment: the convergence experiment's methods at each GU count, and the
paper's claims about the number of GUs as paired differences. Its training and evaluation are
``convergence.train_methods`` (run for real in test_convergence.py); here it is replaced by
made-up per-seed numbers with a known structure, so the test checks what this module adds: one
call per count with that many GUs, the labels, the pairing and the direction of every claim."""

from __future__ import annotations

import json

import numpy as np
import pytest

from jaxdt import evaluation, stats
from jaxdt.experiments import convergence, num_gus

SEEDS = 8
# made-up held-out secure throughput: a seed effect shared by every run (paired), a rise with
# the GU count, DT-RPPO above DT-PPO, Ideal PPO (equal compute) above DT-RPPO
OFFSET = {"dt-ppo": 0.0, "dt-rppo": 0.5, "ideal-ppo": -1.0, "ideal-ppo-equal-compute": 1.0}


@pytest.fixture
def fake_training(monkeypatch):
    calls = []
    world = np.random.default_rng(0).normal(0.0, 1.0, SEEDS)
    noise = np.random.default_rng(1)

    def train_methods(base, seeds, size, cache):
        n = base.scenario["num_gus"]
        calls.append((n, seeds, size))
        methods = {}
        for m in convergence.METHODS:
            per = {
                mode: (world + OFFSET[m] + n / 10 + noise.normal(0, 0.05, seeds)).tolist()
                for mode in evaluation.MODES
            }
            methods[m] = {
                "eval": {mode: {"mean": float(np.mean(v)), "ci95": 0.1} for mode, v in per.items()},
                "per_seed": {"seeds": list(range(seeds)), **per},
                "env_steps": 1,
                "training": {},
            }
        return methods, {}, {"dt-slam": 1.0}

    monkeypatch.setattr(convergence, "train_methods", train_methods)
    return calls


def test_each_count_trains_every_method_and_the_claims_follow_the_data(fake_training, tmp_path):
    folder = num_gus.run(out=str(tmp_path), size="medium", seeds=SEEDS)
    counts = num_gus.COUNTS["medium"]
    assert fake_training == [(n, SEEDS, "medium") for n in counts]
    data = json.loads((folder / "num-gus.json").read_text())
    assert (folder / "num-gus.png").stat().st_size > 0
    for key in ("commit", "versions", "config", "seeds", "wall_s", "methods", "claims"):
        assert key in data, key
    assert set(data["methods"]) == {num_gus.label(m, n) for m in num_gus.METHODS for n in counts}
    claims = data["claims"]
    assert len(claims) == 10  # 5 claims, greedy and sampled
    for c in claims:
        assert set(c) >= set(stats.CLAIM_KEYS) and c["n"] == SEEDS
        assert c["verdict"] == "reproduced", c["claim"]  # every made-up effect is on its side
    rise = next(c for c in claims if c["claim"].startswith("secure throughput rises"))
    assert (rise["a"], rise["b"]) == ("dt-rppo@50GUs", "dt-rppo@10GUs")
    assert rise["diff_mean"] == pytest.approx(4.0, abs=0.1)


def test_a_worse_rppo_is_contradicted(fake_training, tmp_path, monkeypatch):
    monkeypatch.setitem(OFFSET, "dt-rppo", -0.5)
    folder = num_gus.run(out=str(tmp_path), size="medium", seeds=SEEDS)
    claims = json.loads((folder / "num-gus.json").read_text())["claims"]
    vs_ppo = [c for c in claims if c["claim"].startswith("DT-RPPO above DT-PPO")]
    assert len(vs_ppo) == 4 and {c["verdict"] for c in vs_ppo} == {"contradicted"}
