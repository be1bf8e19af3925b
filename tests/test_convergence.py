"""``jaxdt reproduce convergence --quick``: the result file the issue asks for, end to end.

One CI-sized run (one round, tiny learner, 2 seeds, 4 held-out episodes of 20 slots) through the
CLI, killed (SIGKILL) midway and run again with the same arguments; the tests then read its JSON
and check that the rerun reused what the killed process had finished. The numbers of so small a run mean nothing; its shape, the
claims' verdicts and the finiteness of every evaluation number are what is checked.
"""

import json
import math
import os
import pathlib
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from jaxdt import cli, stats
from jaxdt.experiments import convergence

# the module's one CLI run (compiles every program of the experiment) and its cached rerun
pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]

METHODS = ("dt-ppo", "dt-rppo", "ideal-ppo", "ideal-ppo-equal-compute")


ARGV = ["reproduce", "convergence", "--quick", "--seeds", "2"]


def _killed_midway(out):
    """``jaxdt reproduce convergence --quick`` as a subprocess, SIGKILLed at a random instant
    after its DT-SLAM batch is checkpointed (in the Ideal PPO training or its evaluation).
    -> {cache entry: inode} of what it had finished."""
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "jaxdt", *ARGV, "--out", str(out)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    cache, deadline = out / ".cache" / "convergence-quick", time.monotonic() + 500
    while not list(cache.glob("slam-*/round-00000")):
        if proc.poll() is not None:
            pytest.fail(f"reproduce ended before the kill:\n{proc.stdout.read()[-3000:]}")
        assert time.monotonic() < deadline, "the DT-SLAM batch was never checkpointed"
        time.sleep(0.01)
    time.sleep(random.Random(0).uniform(0.0, 3.0))
    proc.send_signal(signal.SIGKILL)
    proc.wait(30)
    proc.stdout.close()
    finished = [*cache.glob("slam-*/round-00000"), *cache.glob("*.json")]
    return {p: p.stat().st_ino for p in finished}


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    """The experiment killed midway, then run again with the same arguments (in process)."""
    out = tmp_path_factory.mktemp("conv")
    finished = _killed_midway(out)
    assert not list(out.glob("convergence-quick*/convergence.json"))  # it died before the end
    assert cli.main([*ARGV, "--out", str(out)]) == 0
    (folder,) = [f for f in out.glob("convergence-quick*") if (f / "convergence.json").is_file()]
    assert (folder / "convergence.png").is_file() and (folder / "convergence.csv").is_file()
    assert (folder / "curves.json").is_file()
    return json.loads((folder / "convergence.json").read_text()), out, finished


def test_result_file_has_every_required_key(result):
    data, _, _ = result
    for key in ("commit", "versions", "config", "seeds", "wall_s", "methods", "claims"):
        assert key in data, key
    assert data["seeds"] == 2 and isinstance(data["seeds"], int)
    assert set(data["versions"]) >= {"jax", "jaxlib", "flax", "optax", "tinygp", "distrax"}
    assert data["config"]["size"] == "quick" and data["config"]["preset"] == "default"
    assert math.isfinite(data["wall_s"]) and data["wall_s"] > 0
    assert set(data["methods"]) == set(METHODS)
    for m in METHODS:
        entry = data["methods"][m]
        for mode in ("greedy", "sampled"):
            ev = entry["eval"][mode]
            assert math.isfinite(ev["mean"]) and math.isfinite(ev["ci95"]), (m, mode)
            assert len(entry["per_seed"][mode]) == 2
            assert all(math.isfinite(v) for v in entry["per_seed"][mode])
        assert entry["per_seed"]["seeds"] == [0, 1]
        assert entry["training"]["label"].startswith("training deployments")
    # equal real interactions, and the equal-compute baseline trains the DT methods' env steps
    real = data["config"]["real_interactions"]
    assert data["methods"]["dt-ppo"]["training"]["real_interactions"] == real
    compute = data["methods"]["ideal-ppo-equal-compute"]
    assert compute["ideal_budget"] == "compute"
    assert compute["env_steps"] == data["methods"]["dt-rppo"]["env_steps"]


def test_claims_are_paired_with_verdicts_and_seed_counts(result):
    data, _, _ = result
    claims = data["claims"]
    assert len(claims) == 7
    for c in claims:
        assert set(c) >= set(stats.CLAIM_KEYS) | {"paper", "seeds_needed", "seeds_needed_basis"}
        assert c["verdict"] in stats.VERDICTS
        assert c["n"] == 2
        assert c["seeds_needed"] is None or c["seeds_needed"] >= convergence.MIN_SEEDS
    pairs = {(c["a"], c["b"]) for c in claims}
    assert pairs == {
        ("dt-rppo", "dt-ppo"),
        ("dt-rppo", "ideal-ppo"),
        ("ideal-ppo-equal-compute", "dt-rppo"),
    }
    assert sum("interactions" in c["metric"] for c in claims) == 1
    assert {c["direction"] for c in claims if "interactions" in c["metric"]} == {-1}


def test_the_killed_run_lost_only_what_was_in_flight(result):
    """What the killed process had finished (the DT-SLAM batch's checkpoint, any Ideal PPO
    batch cached) was reused as it was, not computed again: the same files on disk."""
    data, _, finished = result
    assert finished  # at least the DT-SLAM checkpoint
    for path, inode in finished.items():
        assert path.stat().st_ino == inode, f"{path.name} was written again"
    for path in finished:
        if path.suffix == ".json":  # an Ideal PPO batch: its cost is the killed process's
            cached = json.loads(path.read_text())["result"]
            assert cached["wall_s"] in [v for k, v in data["wall_s_by_part"].items()]


def test_a_second_run_resumes_from_the_cache(result, capsys):
    """Every part is cached: the rerun trains nothing and gives the same numbers."""
    data, out, _ = result
    before = set(out.glob("convergence-quick*"))
    assert cli.main([*ARGV, "--out", str(out)]) == 0
    (folder,) = set(out.glob("convergence-quick*")) - before
    again = json.loads((folder / "convergence.json").read_text())
    for m in METHODS:
        assert again["methods"][m]["per_seed"] == data["methods"][m]["per_seed"]
    assert again["wall_s_by_part"]["dt-slam"] == data["wall_s_by_part"]["dt-slam"]


def test_claim_seed_counts():
    a, b = [4.4, 4.6, 4.5, 4.7], [4.0, 4.2, 4.3, 4.1]
    c = convergence.claim(
        a, b, text="t", paper="+8.6%", a="x", b="y", metric="m", direction=1, paper_fraction=0.086
    )
    assert c["verdict"] == "reproduced" and c["seeds_needed"] >= 16
    assert c["effect_for_seeds_needed"] == pytest.approx(0.086 * 4.15)
    nan = convergence.claim(
        [1.0, float("nan"), 2.0],
        [0.5, 1.0, 1.0],
        text="t",
        paper="p",
        a="x",
        b="y",
        metric="m",
        direction=-1,
    )
    assert nan["n"] == 2 and nan["verdict"] in stats.VERDICTS


def test_preset_paper_names_its_folder(monkeypatch, tmp_path):
    seen = {}

    def fake(name, out, quick, seeds, preset):
        seen.update(name=name, quick=quick, preset=preset)
        return tmp_path

    monkeypatch.setattr(convergence, "run", fake)
    argv = ["reproduce", "convergence", "--quick", "--preset", "paper", "--out", str(tmp_path)]
    assert cli.main(argv) == 0
    assert seen == {"name": "convergence", "quick": True, "preset": "paper"}
    assert convergence.tag("convergence", "paper", "quick") == "convergence-paper-quick"
    assert convergence.tag("convergence", "paper", "full") == "convergence-paper"
    assert convergence.base_config(True, preset="paper").preset == "paper"
    assert cli.main(["reproduce", "schemes", "--preset", "paper"]) == 2


def test_train_takes_a_preset():
    args = cli.build_parser().parse_args(["train", "--preset", "paper"])
    assert args.preset == "paper"
    assert cli.build_parser().parse_args(["train"]).preset is None
    assert cli.main(["train", "--preset", "table1"]) == 2


def test_the_reproduce_notebook_shows_this_run(result, monkeypatch):
    """The reproduce notebook, top to bottom, on the saved run of this module (a user's path:
    a run exists, the notebook shows its figure, evaluation and verdicts); it starts no run."""
    import nbformat
    from nbclient import NotebookClient

    data, out, _ = result
    monkeypatch.setenv("JAXDT_TINY", "1")
    monkeypatch.setenv("JAXDT_OUT", str(out))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    before = sorted(p.name for p in out.iterdir())
    notebooks = pathlib.Path(__file__).resolve().parents[1] / "notebooks"
    nb = nbformat.read(notebooks / "reproduce.ipynb", as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3").execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    assert any("image/png" in o.get("data", {}) for o in outputs), "no figure shown"
    text = "".join(o.get("text", "") for o in outputs)
    assert all(c["claim"] in text for c in data["claims"]), "verdicts not shown"
    assert sorted(p.name for p in out.iterdir()) == before  # nothing new was run


def test_the_twin_experiment_reuses_this_batch_and_decides_its_claims(result, monkeypatch):
    """``jaxdt reproduce twin`` on the same OUT and size: the convergence batch is not trained
    again (slam.run is made to fail); DNN twins fitted on the GPR's own samples, per round."""
    from jaxdt import slam
    from jaxdt.experiments import twin

    _, out, _ = result

    def no_training(*args, **kwargs):
        raise AssertionError("the twin experiment trained again")

    monkeypatch.setattr(slam, "run", no_training)
    folder = twin.run(out=str(out), size="quick")
    data = json.loads((folder / "twin.json").read_text())
    assert (folder / "twin.png").stat().st_size > 0
    for key in ("commit", "versions", "config", "seeds", "wall_s", "claims", "fidelity"):
        assert key in data, key
    assert data["seeds"] == 2
    gpr, dnn = data["twins"]["GPR"], data["twins"]["DNN"]
    assert dnn["samples"]["values"] == gpr["samples"]["values"]  # the same data, paired
    assert all(v > 0 for row in dnn["channel_error_db"]["values"] for v in row)
    assert len(data["claims"]) == 2  # one round: GPR w. Robust vs GPR once, DNN vs GPR
    for c in data["claims"]:
        assert set(c) >= set(stats.CLAIM_KEYS) and c["n"] == 2
        assert c["verdict"] in stats.VERDICTS
    rob = data["claims"][0]
    assert rob["direction"] == -1 and rob["a"] == "GPR w. Robust"
    diff = np.subtract(
        data["twins"]["GPR w. Robust"]["channel_error_db"]["values"],
        gpr["channel_error_db"]["values"],
    )[:, -1]
    assert rob["diff_mean"] == pytest.approx(float(diff.mean()))
