"""DT-SLAM end to end at a tiny size: the loop runs, counts real interactions, fills the fusion buffer,
improves the twin, compiles its learner once for all rounds, and the CLI drives it with clear errors."""

from __future__ import annotations

import json

import chex
import jax
import numpy as np
import pytest

from jaxdt import cli, slam
from jaxdt.experiments import metrics
from jaxdt.rl import ppo
from jaxdt.slam import algorithm
from jaxdt.slam import fit as twin_fit

# notebooks/quickstart.ipynb and twin_explorer.ipynb run exactly this under JAXDT_TINY (the
# batch below and the single run), so their kernels read its programs from the suite's XLA
# cache (tests/test_notebooks.py checks that they agree)
TINY = dict(
    rounds=2,
    deploy_slots=20,
    twin_timesteps=1600,
    gp_steps=8,
    grid_size=12,
    motion_capacity=16,
    buffer_capacity=128,
    ppo={
        "num_envs": 16,
        "num_steps": 50,
        "num_minibatches": 2,
        "num_epochs": 2,
        "hidden_sizes": [32, 32],
    },
    scenario={"num_gus": 6, "num_uavs": 2},
    log=False,
)


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    """DT-PPO and DT-RPPO x 2 seeds as ONE batch of 4 runs, checkpointed every round; and the
    single run of seed 1. Each phase must compile once for every round (a new buffer or twin
    is new data, not a new program): the fit twice (cold first round, then warm starts)."""
    real_train, real_fit = ppo.make_train, twin_fit.make_fit
    ppo.make_train = lambda *a, **k: chex.assert_max_traces(real_train(*a, **k), n=1)
    twin_fit.make_fit = lambda *a, **k: chex.assert_max_traces(real_fit(*a, **k), n=2)
    algorithm._CACHE.clear()
    ckpt = tmp_path_factory.mktemp("slam") / "state"
    try:
        cfg = slam.SlamConfig(method="dt-rppo", **{**TINY, "rounds": 3})
        res = slam.run(cfg, num_seeds=2, methods=("dt-ppo", "dt-rppo"), checkpoint_dir=ckpt)
    finally:
        ppo.make_train, twin_fit.make_fit = real_train, real_fit
        algorithm._CACHE.clear()
    single = slam.run(slam.SlamConfig(method="dt-rppo", **{**TINY, "seed": 1}))
    return res, single, ckpt


def test_rounds_count_interactions_and_fill_the_buffer(batch):
    res = batch[0]
    assert res.methods == ["dt-ppo", "dt-ppo", "dt-rppo", "dt-rppo"] and res.seeds == [0, 1, 0, 1]
    h = res[2].history
    assert h["interactions"] == [20 * 2, 40 * 2, 60 * 2]  # one per UAV report per slot
    assert h["samples"][0] > 0 and h["samples"][-1] >= h["samples"][0]
    for k in (
        "secure_throughput",
        "throughput",
        "eavesdropped",
        "channel_error_db",
        "twin_mismatch",
    ):
        assert np.isfinite(res.history[k]).all() and res.history[k].shape == (4, 3), k
    assert (res.history["twin_mismatch"] >= 0).all()
    assert set(res.timings) == {"deploy", "fit", "train"} and res.timings["train"].shape == (3,)


def test_more_samples_make_a_better_twin(batch):
    err = batch[0].history["channel_error_db"]
    assert (err[:, -1] < err[:, 0]).all()


def test_seed_i_of_a_batch_is_the_single_run(batch):
    res, single = batch[0], batch[1]
    assert single.seeds == [1] and res.seeds[3] == 1 and res.methods[3] == "dt-rppo"
    for k in ("secure_throughput", "throughput", "eavesdropped", "reward", "samples"):
        np.testing.assert_allclose(
            res.history[k][3, 0], single.history[k][0, 0], rtol=1e-4, atol=1e-5, err_msg=k
        )
    np.testing.assert_allclose(
        res.history["channel_error_db"][3, 0], single.history["channel_error_db"][0, 0], rtol=1e-3
    )
    # the other seed is another run
    assert res.history["secure_throughput"][2, 0] != pytest.approx(
        single.history["secure_throughput"][0, 0]
    )


def test_methods_of_a_seed_are_paired_and_differ_only_in_kappa(batch):
    res = batch[0]
    h = res.history
    for s in range(
        2
    ):  # round 1 deploys the same initial policy in the same world with the same keys
        for k in ("secure_throughput", "samples", "channel_error_db"):
            np.testing.assert_allclose(h[k][s, 0], h[k][2 + s, 0], rtol=1e-6, err_msg=k)
    np.testing.assert_allclose(np.asarray(res.twin.kappa), [0.0, 0.0, 0.5, 0.5])
    assert (h["twin_bonus"][:2] == 0).all() and (h["twin_bonus"][2:] > 0).all()
    # the twin policy's entropy after each round: a policy over discrete heads has some
    assert h["twin_entropy"].shape == h["twin_return"].shape and (h["twin_entropy"] > 0).all()


def test_a_batched_run_resumes_exactly(batch, tmp_path):
    import shutil

    res, _, ckpt = batch
    assert sorted(p.name for p in ckpt.iterdir()) == [
        "round-00001",
        "round-00002",
    ]  # the newest two
    shutil.copytree(ckpt / "round-00001", tmp_path / "round-00001")  # as if killed during round 3
    cfg = slam.SlamConfig(method="dt-rppo", **{**TINY, "rounds": 3})
    again = slam.run(
        cfg, num_seeds=2, methods=("dt-ppo", "dt-rppo"), checkpoint_dir=tmp_path, resume=True
    )
    for k in res.history:
        np.testing.assert_allclose(again.history[k], res.history[k], rtol=1e-6, err_msg=k)
    for a, b in zip(jax.tree.leaves(again.policy), jax.tree.leaves(res.policy), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6)
    with pytest.raises(ValueError, match="different configuration"):
        slam.run(cfg, num_seeds=2, methods=("dt-rppo",), checkpoint_dir=tmp_path, resume=True)


def test_a_batch_resumed_after_its_last_round_refits_its_final_twin(batch):
    """Resumed from the checkpoint of its last round, a batch trains nothing and returns the
    same history and policy and a final twin refitted from the kept buffer and hyperparameters
    (what ``jaxdt reproduce twin`` reads after ``convergence`` filled the cache)."""
    res, _, ckpt = batch
    cfg = slam.SlamConfig(method="dt-rppo", **{**TINY, "rounds": 3})
    again = slam.run(
        cfg, num_seeds=2, methods=("dt-ppo", "dt-rppo"), checkpoint_dir=ckpt, resume=True
    )
    for k in res.history:
        np.testing.assert_allclose(again.history[k], res.history[k], rtol=1e-6, err_msg=k)
    assert again.twin is not None
    np.testing.assert_allclose(np.asarray(again.twin.kappa), np.asarray(res.twin.kappa))
    # the refit starts at the last fit's optimum: the same channel map up to the optimiser's
    # tolerance (dB)
    np.testing.assert_allclose(
        np.asarray(again.twin.channel.mean_db), np.asarray(res.twin.channel.mean_db), atol=0.05
    )


def test_static_scenario_fields_cannot_vary_along_the_batch():
    with pytest.raises(ValueError, match="num_gus"):
        slam.run(slam.SlamConfig(**TINY), num_seeds=2, scenarios=[{}, {"num_gus": 7}])
    with pytest.raises(ValueError, match="ideal"):
        slam.run(slam.SlamConfig(**TINY), num_seeds=2, methods=("dt-ppo", "ideal-ppo"))


def test_dt_ppo_has_no_bonus_and_ideal_ppo_runs(batch):
    ideal = slam.run(slam.SlamConfig(method="ideal-ppo", **TINY), num_seeds=2)
    assert ideal.history["secure_throughput"].shape[0] == 2
    assert (
        ideal.history["interactions"][-1] % 2 == 0
        and np.isfinite(ideal.history["secure_throughput"]).all()
    )
    s = metrics.summary(batch[0][0].history)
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


def test_twin_fidelity_reports_every_modelled_variable(batch):
    cfg = slam.SlamConfig(method="dt-rppo", **TINY)
    fid = metrics.twin_fidelity(batch[0][2], cfg, slots=20)
    for k in (
        "channel_relative_error",
        "demand_relative_error",
        "ea_motion_mean_error_m",
        "secure_throughput_real",
        "secure_throughput_twin",
        "secure_throughput_gap",
    ):
        assert np.isfinite(fid[k]) and (k.startswith("secure_throughput_") or fid[k] >= 0), k
    assert fid["channel_relative_error"] < 1.0


def test_convergence_metric_has_no_edge_bias():
    x = [100 * (i + 1) for i in range(8)]
    plateau = {"interactions": x, "secure_throughput": [0, 1, 2, 3, 4, 4, 4, 4]}
    s = metrics.summary(plateau)
    assert s["final_secure_throughput"] == pytest.approx(4.0)
    assert s["interactions_to_95pct"] == 700  # trailing means 0, .5, 1, 2, 3, 3.67, 4, 4
    rising = {"interactions": x[:5], "secure_throughput": [0, 1, 2, 3, 4]}
    assert metrics.summary(rising)["interactions_to_95pct"] == 500  # defined even if still rising
    assert np.isnan(metrics.interactions_to_reach(rising, 10.0))
    assert metrics.interactions_to_reach(plateau, 2.0) == 400


def test_a_stopped_experiment_resumes_its_batch_in_flight(batch, tmp_path, capsys):
    """``jaxdt reproduce``'s batches checkpoint every round under the experiment's cache: a run
    stopped after round 2 of 3 and started again continues from round 3, to the same result."""
    from jaxdt.experiments import common

    cfg = slam.SlamConfig(method="dt-rppo", **{**TINY, "rounds": 3, "log": True})
    methods = ("dt-ppo", "dt-rppo")
    what = (repr(cfg), 2, methods, repr(None), repr(None))
    ckpt = tmp_path / f"slam-{common.cache_key(what)}"

    class Stop(Exception):
        pass

    def stop(r, row):
        if r == 1:
            raise Stop

    with pytest.raises(Stop):
        slam.run(cfg, 2, methods, checkpoint_dir=ckpt, callback=stop)
    capsys.readouterr()
    again = common.slam_batch(cfg, 2, methods, cache_dir=tmp_path)
    assert "resumed after round 2/3" in capsys.readouterr().out
    for k in batch[0].history:
        np.testing.assert_allclose(again.history[k], batch[0].history[k], rtol=1e-6, err_msg=k)


def test_the_run_axis_shards_over_a_mesh(batch):
    """The same batch with its run axis sharded over the test session's 2 host devices: the
    same first round (sampler, fits and PPO all run sharded)."""
    from jaxdt import parallel

    mesh = parallel.make_mesh()
    assert mesh.size == 2
    cfg = slam.SlamConfig(method="dt-rppo", **{**TINY, "rounds": 1})
    res = slam.run(cfg, num_seeds=2, methods=("dt-ppo", "dt-rppo"), mesh=mesh)
    for k in ("secure_throughput", "samples", "channel_error_db", "twin_return", "twin_bonus"):
        np.testing.assert_allclose(
            res.history[k][:, 0], batch[0].history[k][:, 0], rtol=1e-4, atol=1e-5, err_msg=k
        )
    with pytest.raises(ValueError, match="multiple of the number of devices"):
        slam.run(cfg, num_seeds=3, mesh=mesh)


def test_the_policy_observes_the_scenarios_observation_or_ideal_ppos():
    assert slam.SlamConfig().observation == "partial"
    served = slam.SlamConfig(scenario={"observation": "served"})
    assert served.observation == "served"
    assert slam.SlamConfig(method="ideal-ppo", scenario={"observation": "served"}).observation == (
        "ideal"
    )
