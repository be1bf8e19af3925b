"""DT-SLAM end to end at a tiny size: the loop runs, counts real interactions, fills the fusion buffer,
improves the twin, compiles its learner once for all rounds, and the CLI drives it with clear errors."""

from __future__ import annotations

import json

import chex
import numpy as np
import pytest

from jaxdt import cli, slam
from jaxdt.rl import ppo

TINY = dict(
    rounds=2,
    deploy_slots=20,
    twin_timesteps=1600,
    gp_steps=8,
    grid_size=12,
    motion_capacity=16,
    buffer_capacity=128,
    ppo={"num_envs": 16, "num_steps": 50, "num_minibatches": 2, "num_epochs": 2, "hidden_sizes": [32, 32]},
    scenario={"num_gus": 6, "num_uavs": 2},
    log=False,
)


@pytest.fixture(scope="module")
def rppo_history():
    # the learner must compile once for every round: a new twin is new data, not a new program
    real = ppo.make_train

    def guarded(*args, **kwargs):
        return chex.assert_max_traces(real(*args, **kwargs), n=1)

    slam._CACHE.clear()
    ppo.make_train = guarded
    try:
        rppo = slam.run(slam.SlamConfig(method="dt-rppo", **{**TINY, "rounds": 3}))
        # DT-PPO is the same program with kappa = 0 as data: still no retrace
        dtppo = slam.run(slam.SlamConfig(method="dt-ppo", **TINY))
    finally:
        ppo.make_train = real
    return rppo, dtppo


def test_rounds_count_interactions_and_fill_the_buffer(rppo_history):
    h = rppo_history[0]
    assert h["interactions"] == [20 * 2, 40 * 2, 60 * 2]  # one per UAV report per slot
    assert h["samples"][0] > 0 and h["samples"][-1] >= h["samples"][0]
    for k in ("secure_throughput", "throughput", "eavesdropped", "channel_error_db", "twin_mismatch"):
        assert np.isfinite(h[k]).all(), k
    assert all(m >= 0 for m in h["twin_mismatch"])


def test_more_samples_make_a_better_twin(rppo_history):
    err = rppo_history[0]["channel_error_db"]
    assert err[-1] < err[0]


def test_dt_ppo_has_no_bonus_and_ideal_ppo_runs(rppo_history):
    h = rppo_history[1]
    assert len(h["secure_throughput"]) == 2
    assert float(h["twin"].kappa) == 0.0 and float(rppo_history[0]["twin"].kappa) == 0.5
    assert all(b == 0.0 for b in h["twin_bonus"]) and all(b > 0 for b in rppo_history[0]["twin_bonus"])
    ideal = slam.run(slam.SlamConfig(method="ideal-ppo", **TINY))
    assert ideal["interactions"][-1] % 2 == 0 and np.isfinite(ideal["secure_throughput"]).all()
    s = slam.summary(h)
    assert set(s) == {"final_secure_throughput", "interactions_to_95pct"}


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="method"):
        slam.SlamConfig(method="magic")
    with pytest.raises(ValueError, match="kappa"):
        slam.SlamConfig(kappa=-1.0)
    with pytest.raises(ValueError, match="num_guss"):
        slam.SlamConfig(scenario={"num_guss": 3})


def test_cli_train_writes_a_run_folder_and_evaluate_reads_it(tmp_path, capsys):
    sets = [f"{k}={json.dumps(v)}" for k, v in TINY.items() if k != "rounds"] + ["rounds=1"]
    args = ["train", "--out", str(tmp_path), "--name", "t"]
    for s in sets:
        args += ["--set", s]
    assert cli.main(args) == 0
    run = tmp_path / "t"
    for f in ("config.json", "metrics.json", "training.png"):
        assert (run / f).is_file(), f
    assert (run / "checkpoint").exists()
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["interactions"] == [40]
    assert cli.main(["evaluate", str(run), "--slots", "10"]) == 0
    ev = json.loads((run / "evaluation.json").read_text())
    assert np.isfinite(ev["secure_throughput"])


@pytest.mark.parametrize(
    "argv, message",
    [
        (["train", "--set", "rounds"], "expected key=value"),
        (["train", "--set", "roundz=3"], "unknown setting"),
        (["train", "--set", "rounds=0"], "rounds"),
        (["train", "--config", "/no/such/file.json"], "not found"),
        (["evaluate", "/no/such/run"], "not a run folder"),
        (["reproduce", "nope"], "unknown experiment"),
        (["bench", "nope"], "unknown benchmark"),
        (["train", "--resume", "/no/such/run"], "not a resumable run folder"),
        (["sweep"], "at least one --grid"),
        (["sweep", "--grid", "follower=static,patrol"], "fixes array shapes"),
        (["sweep", "--grid", "jamming_power_dbm=18,99"], "jamming_power_dbm=99"),
        (["train", "--set", "ppo.num_env=5"], "did you mean ppo.num_envs?"),
        (["train", "--set", "ppo.gamma=abc"], "ppo.gamma='abc' must be a number"),
        (["train", "--set", "scenario.num_guss=5"], "did you mean scenario.num_gus?"),
    ],
)
def test_cli_errors_are_one_line_and_exit_2(argv, message, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


def test_twin_fidelity_reports_every_modelled_variable(rppo_history):
    cfg = slam.SlamConfig(method="dt-rppo", **TINY)
    fid = slam.twin_fidelity(rppo_history[0], cfg, slots=20)
    for k in ("channel_relative_error", "demand_relative_error", "ea_motion_mean_error_m",
              "secure_throughput_real", "secure_throughput_twin", "secure_throughput_gap"):
        assert np.isfinite(fid[k]) and (k.startswith("secure_throughput_") or fid[k] >= 0), k
    assert fid["channel_relative_error"] < 1.0


def test_convergence_metric_has_no_edge_bias():
    x = [100 * (i + 1) for i in range(8)]
    plateau = {"interactions": x, "secure_throughput": [0, 1, 2, 3, 4, 4, 4, 4]}
    s = slam.summary(plateau)
    assert s["final_secure_throughput"] == pytest.approx(4.0)
    assert s["interactions_to_95pct"] == 700  # trailing means 0, .5, 1, 2, 3, 3.67, 4, 4
    rising = {"interactions": x[:5], "secure_throughput": [0, 1, 2, 3, 4]}
    assert slam.summary(rising)["interactions_to_95pct"] == 500  # defined even if still rising
    assert np.isnan(slam.interactions_to_reach(rising, 10.0))
    assert slam.interactions_to_reach(plateau, 2.0) == 400
