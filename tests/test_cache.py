"""The per-run result cache of long experiments (``jaxdt.experiments.common.cached``)."""

from __future__ import annotations

from jaxdt.experiments import common


def test_cache_computes_once_and_never_reuses_stale_results(tmp_path, monkeypatch):
    calls = []

    def compute():
        calls.append(1)
        return {"secure_throughput": 1.5 * len(calls)}

    what = ("final_deployment", {"num_gus": 10, "seed": 3}, 200)
    assert (
        common.cached(tmp_path, what, lambda: None) is None
    )  # a lookup that misses stores nothing
    assert list(tmp_path.iterdir()) == []
    first = common.cached(tmp_path, what, compute)
    assert (
        common.cached(tmp_path, what, compute) == first == {"secure_throughput": 1.5}
        and len(calls) == 1
    )
    assert common.cached(tmp_path, what, lambda: None) == first  # lookup-only hit
    # another run, or the same run under changed model code, is a different entry
    assert (
        common.cached(tmp_path, ("final_deployment", {"num_gus": 10, "seed": 4}, 200), compute)[
            "secure_throughput"
        ]
        == 3.0
    )
    monkeypatch.setattr(common, "model_fingerprint", lambda: "changed-model-code")
    assert common.cached(tmp_path, what, compute)["secure_throughput"] == 4.5 and len(calls) == 3
    assert (
        common.cached(None, what, compute)["secure_throughput"] == 6.0
    )  # no cache dir: always computes
    assert not list(tmp_path.glob("*.tmp"))  # writes are atomic renames


def test_fingerprint_covers_the_model_code():
    fp = common.model_fingerprint()
    assert len(fp) == 16 and fp == common.model_fingerprint()
    assert {
        "envs",
        "rl",
        "twin",
        "slam",
        "rollout.py",
        "physics.py",
        "sweep.py",
        "experiments",
    } <= set(common._MODEL_CODE)
