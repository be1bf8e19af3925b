"""Every bad setting is one line, exit code 2, and leaves nothing behind.

The CLI is driven in process (``cli.main(argv)``) with generated bad keys (random identifiers at
each level, one-edit typos of real keys) and bad values (strings, bools, negatives, floats for
integers, NaN); each must fail in validation, before anything is compiled or any run folder is
created. Two subprocess cases check that no traceback reaches a real terminal. The library's
own entry points (``PPOConfig``, ``ScenarioConfig.replace``, ``jaxdt.make``,
``ppo.validate_overrides``) are checked to name the field.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import pathlib
import subprocess
import sys

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxdt
from jaxdt import cli, config, experiments, slam, validation
from jaxdt.rl import ppo

ROOT = pathlib.Path(__file__).resolve().parents[1]
SETTINGS = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)

TOP = sorted(f.name for f in dataclasses.fields(slam.SlamConfig))
LEVELS = {
    "": TOP,
    "scenario.": sorted(f.name for f in dataclasses.fields(jaxdt.ScenarioConfig)),
    "ppo.": sorted(f.name for f in dataclasses.fields(ppo.PPOConfig)),
}
# numeric fields whose allowed range starts at >= 0, so any negative value is bad
# a table: one row per line reads better than one item per line
POSITIVE_INTS = {
    "": ["rounds", "deploy_slots", "twin_timesteps", "buffer_capacity", "window", "gp_steps",
         "grid_size", "motion_capacity"],
    "scenario.": ["num_gus", "num_uavs", "episode_length", "ea_rings", "ea_angles",
                  "shadow_features", "num_hotspots"],
    "ppo.": ["num_envs", "num_steps", "num_epochs", "num_minibatches"],
}  # fmt: skip
# a table: one row per line reads better than one item per line
NONNEGATIVE_FLOATS = {
    "": ["kappa", "delta_min", "demand_forget"],
    "scenario.": ["area_size", "altitude", "v_max", "t_fly", "packet_mbit", "uav_buffer_mbit",
                  "lam", "rate_scale", "hotspot_radius_m"],
    "ppo.": ["gamma", "clip_eps", "vf_coef", "max_grad_norm", "actor_lr", "critic_lr",
             "adam_eps", "reward_scale"],
}  # fmt: skip


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    """``cli.main(argv)`` -> (exit code, stdout, stderr), captured without pytest fixtures (so it
    can run many times inside one hypothesis test)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(argv)
    return code, out.getvalue(), err.getvalue()


def assert_one_line_exit_2(argv: list[str], out_dir: pathlib.Path, *needles: str) -> str:
    before = sorted(out_dir.iterdir())
    code, _, err = run_cli(argv)
    lines = err.strip().splitlines()
    assert code == 2, (argv, code, err)
    assert len(lines) == 1, (argv, err)
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], (argv, needle, err)
    assert sorted(out_dir.iterdir()) == before == [], f"{argv} left {before}"
    return lines[0]


@pytest.fixture
def out_dir(tmp_path):
    d = tmp_path / "runs"
    d.mkdir()
    return d


# --- generated bad keys ---------------------------------------------------------------------

identifiers = st.from_regex(r"[a-z][a-z0-9_]{0,14}", fullmatch=True)


@st.composite
def typos(draw, valid: list[str]) -> str:
    """One edit (delete, insert, replace, swap) of a real key, which is then not a key."""
    key = draw(st.sampled_from(valid))
    i = draw(st.integers(0, len(key) - 1))
    c = draw(st.sampled_from("abcdefghijklmnopqrstuvwxyz_"))
    edit = draw(st.sampled_from(["delete", "insert", "replace", "swap"]))
    if edit == "delete":
        typo = key[:i] + key[i + 1 :]
    elif edit == "insert":
        typo = key[:i] + c + key[i:]
    elif edit == "replace":
        typo = key[:i] + c + key[i + 1 :]
    else:
        j = min(i + 1, len(key) - 1)
        typo = key[:i] + key[j] + key[i + 1 : j] + key[i] + key[j + 1 :] if j > i else key + c
    return typo


@SETTINGS
@given(level=st.sampled_from(list(LEVELS)), data=st.data())
def test_unknown_keys_at_every_level(out_dir, level, data):
    key = data.draw(identifiers.filter(lambda k: k not in LEVELS[level]), label="key")
    err = assert_one_line_exit_2(
        ["train", "--out", str(out_dir), "--set", f"{level}{key}=1"], out_dir, f"{level}{key}"
    )
    assert "unknown setting" in err


@SETTINGS
@given(level=st.sampled_from(list(LEVELS)), data=st.data())
def test_typos_of_real_keys_name_the_closest_key(out_dir, level, data):
    valid = LEVELS[level]
    typo = data.draw(typos(valid).filter(lambda k: k and k not in valid), label="typo")
    err = assert_one_line_exit_2(
        ["train", "--out", str(out_dir), "--set", f"{level}{typo}=3"], out_dir, f"{level}{typo}"
    )
    suggestion = validation.closest(typo, valid)
    assert suggestion is not None and f"did you mean {level}{suggestion}?" in err


# --- generated bad values -------------------------------------------------------------------

words = st.from_regex(r"[a-z][a-z_]{0,9}", fullmatch=True).filter(
    lambda w: w not in ("true", "false", "null")
)


@st.composite
def bad_numbers(draw) -> tuple[str, str]:
    """(``level.field``, a value text that field must reject)."""
    level = draw(st.sampled_from(list(LEVELS)))
    integer = draw(st.booleans())
    field = draw(st.sampled_from((POSITIVE_INTS if integer else NONNEGATIVE_FLOATS)[level]))
    kinds = ["word", "bool", "negative", "nan", "list"] + (["float"] if integer else [])
    kind = draw(st.sampled_from(kinds))
    if kind == "word":
        value = draw(words)
    elif kind == "bool":
        value = draw(st.sampled_from(["true", "false"]))
    elif kind == "negative":
        neg = st.integers(-(10**9), -1) if integer else st.floats(-1e9, -1e-6)
        value = json.dumps(draw(neg))
    elif kind == "nan":
        value = draw(st.sampled_from(["NaN", "Infinity", "-Infinity"]))
    elif kind == "list":
        value = json.dumps(draw(st.lists(st.integers(1, 9), max_size=3)))
    else:
        value = json.dumps(draw(st.floats(0.01, 1e6).filter(lambda x: not x.is_integer())))
    return f"{level}{field}", value


@SETTINGS
@given(item=bad_numbers())
def test_bad_values_at_every_level_name_key_and_value(out_dir, item):
    key, value = item
    err = assert_one_line_exit_2(
        ["train", "--out", str(out_dir), "--set", f"{key}={value}"], out_dir, f"{key}=", " must be "
    )
    assert f"{key}={cli.parse_value(value)!r}" in err  # NaN shows as nan


@SETTINGS
@given(item=bad_numbers())
def test_bad_values_in_a_config_file(out_dir, item, tmp_path_factory):
    key, value = item
    *sections, field = key.split(".")
    body = {field: cli.parse_value(value)}
    for s in sections:
        body = {s: body}
    path = tmp_path_factory.mktemp("cfg") / "bad.json"
    path.write_text(json.dumps(body))  # NaN / Infinity are written as JSON's extensions
    assert_one_line_exit_2(["train", "--out", str(out_dir), "--config", str(path)], out_dir, key)


# --- config files, sections, resume, sweep --------------------------------------------------


@pytest.mark.parametrize(
    "text, line",
    [
        ('{"rounds": 3,\n "kappa": }\n', 2),
        ('{"rounds": 3\n\n "kappa": 1}', 3),
        ("{'rounds': 3}", 1),
        ('{"ppo": {"num_envs": 4,}}', 1),
        ("", 1),
    ],
)
def test_malformed_json_file_names_file_and_line(out_dir, tmp_path, text, line):
    path = tmp_path / "broken.json"
    path.write_text(text)
    argv = ["train", "--out", str(out_dir), "--config", str(path)]
    assert_one_line_exit_2(argv, out_dir, str(path), f"line {line}", "not valid JSON")


@pytest.mark.parametrize(
    "body, needle",
    [
        ([1, 2], "JSON object"),
        ({"scenario": 5}, "scenario=5 must be a dict"),
        ({"ppo": "fast"}, "ppo='fast' must be a dict"),
        ({"ppo": {"num_env": 5}}, "did you mean ppo.num_envs?"),
        ({"scenario": {"num_gus": "many"}}, "scenario.num_gus='many'"),
        ({"ppo": {"total_timesteps": 10}}, "ppo.total_timesteps cannot be set here"),
        ({"ppo": {"num_minibatches": 7}}, "ppo.num_minibatches=7 must be a divisor"),
        ({"method": "magic"}, "method='magic'"),
        ({"ideal_steps": 0}, "ideal_steps=0"),
        ({"scenario": {"num_uavs": 2, "fixed_jammer": 2}}, "fixed_jammer=2"),
    ],
)
def test_config_file_sections_are_checked(out_dir, tmp_path, body, needle):
    path = tmp_path / "c.json"
    path.write_text(json.dumps(body))
    assert_one_line_exit_2(["train", "--out", str(out_dir), "--config", str(path)], out_dir, needle)


def test_batch_that_does_not_split_over_the_devices(out_dir):
    assert jax.device_count() >= 2, "tests/conftest.py gives every test session a 2-device mesh"
    argv = [
        "train",
        "--out",
        str(out_dir),
        "--set",
        "ppo.num_envs=3",
        "--set",
        "ppo.num_minibatches=2",
    ]
    assert_one_line_exit_2(
        argv, out_dir, "ppo.num_envs=3 must be a multiple of the number of devices"
    )


def test_unreadable_config_file(out_dir, tmp_path):
    path = tmp_path / "binary.json"
    path.write_bytes(b"\xff\xfe\x00garbage")
    assert_one_line_exit_2(
        ["train", "--out", str(out_dir), "--config", str(path)], out_dir, "binary.json"
    )


@pytest.mark.parametrize(
    "sets, needle",
    [
        (["ppo.num_env=5"], "did you mean ppo.num_envs?"),
        (["ppo.gamma=abc"], "ppo.gamma='abc'"),
        (["scenario.num_gus=0"], "scenario.num_gus=0"),
        (["roundz=3"], "did you mean rounds?"),
        (["kappa=0.9", "rounds=4"], "only rounds and log may change on resume, not ['kappa']"),
        (["scenario.num_gus=12"], "not ['scenario']"),
    ],
)
def test_resume_validates_before_touching_the_run(tmp_path, monkeypatch, sets, needle):
    run = tmp_path / "runs" / "old"
    (run / "state").mkdir(parents=True)
    saved = json.dumps(dataclasses.asdict(slam.SlamConfig(rounds=2)))
    (run / "config.json").write_text(saved)
    monkeypatch.setattr(slam, "has_checkpoint", lambda folder: True)
    argv = ["train", "--resume", str(run)] + [a for s in sets for a in ("--set", s)]
    code, _, err = run_cli(argv)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert (run / "config.json").read_text() == saved
    assert sorted(p.name for p in run.iterdir()) == ["config.json", "state"]


def test_resume_with_a_broken_config_json(tmp_path, monkeypatch):
    run = tmp_path / "old"
    (run / "state").mkdir(parents=True)
    (run / "config.json").write_text('{"rounds": 2,,}')
    monkeypatch.setattr(slam, "has_checkpoint", lambda folder: True)
    code, _, err = run_cli(["train", "--resume", str(run)])
    assert code == 2 and "config.json" in err and "line 1" in err, err


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--set", "ppo.gama=0.9"], "did you mean ppo.gamma?"),
        (["--set", "final_fraction=abc"], "final_fraction='abc'"),
        (["--set", "total_timestep=2"], "did you mean total_timesteps?"),
        (["--set", "scenario.num_uavs=-1"], "scenario.num_uavs=-1"),
        (["--set", "ppo.log_info_keys=[]"], "ppo.log_info_keys cannot be set here"),
        (["--grid", "num_guss=10,20"], "did you mean grid.num_gus?"),
        (["--seeds", "0"], "seeds=0"),
    ],
)
def test_sweep_validates_before_creating_a_folder(out_dir, extra, needle):
    argv = ["sweep", "--out", str(out_dir), "--grid", "lam=0.5,1.0"] + extra
    assert_one_line_exit_2(argv, out_dir, needle)


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["reproduce", "kappa", "--association", "max_weight"], "convergence"),
        (["reproduce", "all", "--association", "max_weight"], "per-GU head"),
        (["reproduce", "heads", "--size", "medium", "--association", "schedule"], "per-GU"),
        (["reproduce", "convergence", "--association", "maxweight"], "max_weight"),
    ],
)
def test_reproduce_association_is_checked_before_any_run(out_dir, argv, needle):
    assert_one_line_exit_2([*argv, "--out", str(out_dir)], out_dir, "--association", needle)


def test_reproduce_association_names_and_folders():
    """The CLI's copy of the associations is jaxdt.config's (it avoids importing jax at start);
    a run under another association has its own folder and cache name, and the default's config
    is left as it was (so its cache keys and the committed results are unchanged)."""
    from jaxdt.experiments import claims, convergence

    assert experiments.ASSOCIATIONS_OF == config.ASSOCIATIONS
    assert claims.tag("convergence", "default", "medium") == "convergence-medium"
    assert (
        claims.tag("convergence", "default", "medium", "max_weight")
        == "convergence-max-weight-medium"
    )
    assert claims.tag("schemes", "default", "full", "schedule") == "schemes-schedule"
    base = convergence.base_config(size="medium")
    assert claims.with_association(base, "per_gu") is base
    mw = claims.with_association(base, "max_weight")
    assert mw.scenario_config().association == "max_weight" and base.scenario == {}
    with pytest.raises(ValueError, match="per-GU head only"):
        experiments.run("twin", association="max_weight")


def test_argparse_errors_are_one_line_too(out_dir):
    assert_one_line_exit_2(["train", "--out", str(out_dir), "--bogus"], out_dir, "--bogus")
    assert_one_line_exit_2(["evaluate", "r", "--slots", "x"], out_dir, "--slots")


# --- subprocesses: what a terminal sees -----------------------------------------------------


def _python_m_jaxdt(*args: str, cwd: pathlib.Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run(
        [sys.executable, "-m", "jaxdt", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_python_m_jaxdt_bad_setting_prints_no_traceback(tmp_path):
    res = _python_m_jaxdt("train", "--set", "ppo.num_env=5", cwd=tmp_path)  # default --out runs
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip().splitlines() == [
        "jaxdt train: error: unknown setting ppo.num_env: did you mean ppo.num_envs?"
    ]
    assert list(tmp_path.iterdir()) == []  # no runs/ folder at all


def test_python_m_jaxdt_version(tmp_path):
    res = _python_m_jaxdt("--version", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == f"jaxdt {cli.version()}"
    assert cli.version() == jaxdt.__version__


# --- help -----------------------------------------------------------------------------------


def _help(*argv: str) -> str:
    code, out, err = run_cli([*argv, "--help"])
    assert code == 0, err
    return out


def _examples(text: str) -> list[str]:
    tail = text.split("examples:", 1)[1]
    return [ln for ln in tail.splitlines() if ln.strip().startswith("jaxdt ")]


@pytest.mark.parametrize("command", ["train", "evaluate", "sweep", "reproduce", "bench"])
def test_every_subcommand_help_has_two_examples(command):
    assert len(_examples(_help(command))) >= 2
    assert len(_examples(_help())) >= 2


def test_train_help_lists_every_set_key():
    text = _help("train")
    for level, names in LEVELS.items():
        for name in names:
            if (level, name) in (("", "scenario"), ("", "ppo"), ("ppo.", "total_timesteps")):
                continue
            assert f"{level}{name}" in text, name
    for method in slam.METHODS:
        assert method in text


def test_reproduce_and_bench_help_list_their_choices():
    text = _help("reproduce")
    for name in experiments.names():
        assert name in text
    text = _help("bench")
    for name in cli.BENCHMARKS:
        assert name in text
    grid = _help("sweep").split("--grid fields", 1)[1].split("--set keys", 1)[0]
    assert "jam_scheme" in grid and "lam" in grid and "follower" not in grid


def test_version_flag_in_process():
    code, out, _ = run_cli(["--version"])
    assert code == 0 and out.strip() == f"jaxdt {jaxdt.__version__}"


# --- the library's entry points name the field ----------------------------------------------


@pytest.mark.parametrize(
    "field, value",
    [
        ("gamma", "abc"),
        ("gamma", float("nan")),
        ("num_envs", 5.5),
        ("num_envs", True),
        ("hidden_sizes", "x"),
        ("hidden_sizes", (64, 0)),
        ("activation", 3),
        ("anneal_lr", "yes"),
        ("log_info_keys", ("a", 1)),
        ("bonus_info_key", 3),
        ("log_every", 1.0),
        ("ent_coef", None),
    ],
)
def test_ppo_config_names_the_field_on_a_wrong_type(field, value):
    with pytest.raises(ValueError, match=rf"^PPOConfig\.{field}="):
        ppo.PPOConfig(**{field: value})


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"num_env": 5}, "unknown setting ppo.num_env: did you mean ppo.num_envs?"),
        ({"gamma": "abc"}, "ppo.gamma='abc' must be a number in (0.0, 1.0]"),
        ({"num_envs": 5.5}, "ppo.num_envs=5.5 must be an integer >= 1"),
        ({"vf_coef": -1}, "ppo.vf_coef=-1 must be a number > 0"),
        ({"hidden_sizes": "x"}, "ppo.hidden_sizes='x' must be"),
        ({"hidden_sizes": [64, -1]}, "ppo.hidden_sizes=[64, -1] must be"),
        ({"zzzzzz": 1}, "unknown setting ppo.zzzzzz: valid: ['activation'"),
    ],
)
def test_validate_overrides_messages(overrides, message):
    with pytest.raises(ValueError) as e:
        ppo.validate_overrides(overrides)
    assert str(e.value).startswith(message), str(e.value)


def test_validate_overrides_accepts_good_settings_and_json_lists():
    ppo.validate_overrides({})
    ppo.validate_overrides(
        {
            "num_envs": 8,
            "gamma": 0.9,
            "hidden_sizes": [32, 32],
            "log_info_keys": ["secure_throughput"],
            "anneal_lr": False,
        }
    )
    config.validate_overrides({"num_gus": 10, "jam_scheme": "no_jamming"})


def test_scenario_entry_points_name_the_field():
    with pytest.raises(
        ValueError, match=r"unknown scenario field ScenarioConfig\.num_guss: did you mean"
    ):
        jaxdt.ScenarioConfig().replace(num_guss=3)
    with pytest.raises(ValueError, match=r"^ScenarioConfig\.num_gus='abc' must be an integer"):
        jaxdt.ScenarioConfig().replace(num_gus="abc")
    with pytest.raises(ValueError, match=r"^ScenarioConfig\.num_uavs=1\.5 must be an integer"):
        jaxdt.make("SecureUAV-v0", num_uavs=1.5)
    with pytest.raises(ValueError, match=r"^ScenarioConfig\.v_max=nan must be a number"):
        jaxdt.make("SecureUAV-v0", v_max=float("nan"))
    with pytest.raises(ValueError, match=r"^ScenarioConfig\.ea_refine=1 must be a bool"):
        jaxdt.ScenarioConfig(ea_refine=1)
    with pytest.raises(ValueError, match=r"^scenario\.num_gus=0 must be an integer"):
        config.validate_overrides({"num_gus": 0})
    with pytest.raises(ValueError, match=r"did you mean scenario\.num_uavs\?"):
        config.validate_overrides({"num_uav": 2})


def test_validation_helpers():
    assert validation.is_int(3) and not validation.is_int(True) and not validation.is_int(3.0)
    assert validation.is_number(2.5) and not validation.is_number(False)
    assert not validation.is_number(float("nan")) and not validation.is_number("1")
    assert validation.is_int(np.int32(3)) and validation.is_number(np.float32(0.5))
    assert not validation.is_int(np.bool_(True)) and not validation.is_number(np.bool_(True))
    assert validation.closest("num_env", ["num_envs", "gamma"]) == "num_envs"
    assert validation.closest("zzz", ["num_envs", "gamma"]) is None
    with pytest.raises(ValueError, match=r"^Owner\.x=-1 must be >= 0$"):
        validation.check("Owner", "x", -1, False, ">= 0")
    validation.check("Owner", "x", 1, True, ">= 0")


def test_resume_allows_rounds_and_log_only():
    saved = dataclasses.asdict(slam.SlamConfig(rounds=2, ppo={"hidden_sizes": [32, 32]}))
    saved = json.loads(json.dumps(saved))  # as config.json holds it
    old = cli.slam_config(saved)
    more = cli.slam_config(cli.apply_overrides(saved, ["rounds=5", "log=false"]))
    assert cli.changed_fields(old, more, may_change=("rounds", "log")) == []
    other = cli.slam_config(cli.apply_overrides(saved, ["ppo.hidden_sizes=[64, 64]"]))
    assert cli.changed_fields(old, other, may_change=("rounds", "log")) == ["ppo"]
