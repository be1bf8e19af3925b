"""Several processes on loopback (jax.distributed, gloo): `jaxdt train --distributed`.

Each test launches real OS processes of the CLI (as a user would on several hosts) with a tiny
DT-SLAM configuration, one CPU device per process, every launch under a timeout.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time

import pytest

# a table: one row per line reads better than one item per line
TINY = [
    "rounds=2", "deploy_slots=10", "twin_timesteps=800", "gp_steps=3", "grid_size=8",
    "buffer_capacity=64", "motion_capacity=16", "ppo.num_envs=16", "ppo.num_steps=50",
    "ppo.num_minibatches=2", "ppo.num_epochs=1", "ppo.hidden_sizes=[16]", "scenario.num_gus=4",
    "scenario.num_uavs=2", "scenario.episode_length=20",
]  # fmt: skip


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(devices: int = 1) -> dict:
    env = dict(os.environ)
    env["XLA_FLAGS"] = (
        f"--xla_force_host_platform_device_count={devices} "
        + os.environ.get("JAXDT_TEST_COMPILE_FLAGS", "")
    ).strip()
    env["JAX_PLATFORMS"] = "cpu"
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _train_cmd(*extra: str) -> list[str]:
    return [sys.executable, "-m", "jaxdt.cli", "train", *extra]


def _launch(num: int, port: int, args: list[str], log_dir) -> list[subprocess.Popen]:
    procs = []
    for i in range(num):
        log = open(log_dir / f"p{i}.log", "w")
        cmd = _train_cmd(
            *args,
            "--distributed",
            "--coordinator",
            f"127.0.0.1:{port}",
            "--num-processes",
            str(num),
            "--process-id",
            str(i),
            "--heartbeat-timeout",
            "10",
        )
        procs.append(subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=_env()))
    return procs


def _wait(procs, timeout: float) -> list[int]:
    deadline = time.monotonic() + timeout
    codes = []
    for p in procs:
        try:
            codes.append(p.wait(max(1.0, deadline - time.monotonic())))
        except subprocess.TimeoutExpired:
            for q in procs:
                q.kill()
            pytest.fail(f"a process did not finish within {timeout} s")
    return codes


def _checksums(text: str) -> list[float]:
    return [float(x) for x in re.findall(r"policy checksum ([-0-9.e+]+)", text)]


def _metrics(run) -> dict:
    return json.loads((run / "metrics.json").read_text())


def test_two_processes_equal_one_and_resume(tmp_path):
    """2 processes (1 device each) == 1 process with the same global batch and seed; a resumed
    distributed run == the uninterrupted one."""
    # the 1-process reference runs alongside the first distributed launch (its peers spend much
    # of their time waiting on each other)
    single_log = open(tmp_path / "single.log", "w")
    single = subprocess.Popen(
        _train_cmd(
            *sum([["--set", s] for s in TINY], []), "--out", str(tmp_path), "--name", "single"
        ),
        env=_env(),
        stdout=single_log,
        stderr=subprocess.STDOUT,
    )
    # the same run on 2 processes, stopped after round 1 ...
    first = sum([["--set", s] for s in TINY], []) + [
        "--set",
        "rounds=1",
        "--out",
        str(tmp_path),
        "--name",
        "dist",
    ]
    logs = tmp_path / "logs1"
    logs.mkdir()
    assert _wait(_launch(2, _port(), first, logs), 400) == [0, 0], (logs / "p0.log").read_text()[
        -3000:
    ]
    assert _wait([single], 400) == [0], (tmp_path / "single.log").read_text()[-3000:]
    (ref,) = _checksums((tmp_path / "single.log").read_text())
    # ... then resumed on 2 processes for round 2
    logs = tmp_path / "logs2"
    logs.mkdir()
    again = ["--resume", str(tmp_path / "dist"), "--set", "rounds=2"]
    assert _wait(_launch(2, _port(), again, logs), 400) == [0, 0], (logs / "p0.log").read_text()[
        -3000:
    ]
    sums = [_checksums((logs / f"p{i}.log").read_text())[0] for i in range(2)]
    assert sums[0] == sums[1], f"processes ended with different parameters: {sums}"
    assert sums[0] == pytest.approx(ref, rel=1e-5), (sums, ref)
    a, b = _metrics(tmp_path / "single"), _metrics(tmp_path / "dist")
    assert a["interactions"] == b["interactions"]
    for k in ("secure_throughput", "twin_return", "channel_error_db", "samples"):
        assert b[k] == pytest.approx(a[k], rel=1e-4, abs=1e-5), k
    assert (tmp_path / "dist" / "checkpoint").exists() and not (tmp_path / "dist-2").exists()


def test_killed_peer_fails_fast(tmp_path):
    """Kill process 1 mid-run: process 0 must exit non-zero within a bounded time, not hang."""
    args = sum([["--set", s] for s in TINY], []) + ["--set", "rounds=50", "--out", str(tmp_path)]
    procs = _launch(2, _port(), args, tmp_path)
    log0 = tmp_path / "p0.log"
    deadline = time.monotonic() + 300
    # both processes have joined and process 0 has started the run (it prints this line after
    # jax.distributed.initialize returned, i.e. once every peer connected)
    while "jaxdt train:" not in log0.read_text():
        assert procs[0].poll() is None, log0.read_text()[-3000:]
        assert time.monotonic() < deadline, "the run never started"
        time.sleep(0.5)
    time.sleep(5.0)  # into the first round's compiles and collectives
    os.kill(procs[1].pid, signal.SIGKILL)
    t_kill = time.monotonic()
    try:
        code = procs[0].wait(120)
    except subprocess.TimeoutExpired:
        procs[0].kill()
        pytest.fail("process 0 still running 120 s after its peer was killed")
    assert code != 0
    assert time.monotonic() - t_kill < 120
    text = log0.read_text()
    assert "fatal" in text.lower() or "error" in text.lower(), text[-2000:]
