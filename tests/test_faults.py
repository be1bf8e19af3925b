"""Faults: a DT-SLAM run killed at any instant resumes from its last complete round, exactly.

Two levels. The checkpoint writer itself is killed (SIGKILL) at 20 random instants while it
saves round after round: every time, what is on disk loads as ONE round, arrays and metadata
alike. Then a real ``jaxdt train`` is killed at 20 instants over its saves and resumed after
each: its finished run equals the uninterrupted one (a ``python -m jaxdt`` of its own). The
killed and resumed processes run the CLI's ``main`` in children of a forkserver that imported it
once, so each of the 22 starts costs the resume, not the imports.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import pathlib
import pickle
import random
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from jaxdt.slam import state as slam_state


def _writer(folder: str, conn) -> None:
    """Save round r's state (every leaf = r) and metadata (history of r + 1 entries) for
    r = start, start + 1, ...; send r once round r is complete on disk. Runs in a child of the
    forkserver, which imported the state module once: a child starts in milliseconds, so the
    trials cost saves, not interpreter starts."""
    from jaxdt.slam import state as st

    latest = st.latest_round(folder)
    for r in range(0 if latest is None else latest + 1, 100_000):
        s = st.SlamState(
            policy={"w": np.full((64, 64), r, np.float32)},
            env_state=np.full(8, r),
            buffer=np.full((256, 4), r, np.float32),
            counts=np.full((2, 6), r, np.float32),
            key=np.full(2, r, np.uint32),
            t_slot=np.asarray(r, np.int32),
        )
        st.save(folder, r, s, {"history": {"x": list(range(r + 1))}})
        conn.send(r)


def _start_writer(ctx, folder):
    """-> (process, receiving end): the writer on ``folder`` in a fresh forked child."""
    recv, send = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_writer, args=(str(folder), send), daemon=True)
    p.start()
    send.close()  # the child holds the only sending end: its death ends the stream
    return p, recv


def _rounds_sent(recv) -> list[int]:
    """Every round the (killed) writer announced; a message cut by the kill ends the stream."""
    out = []
    while True:
        try:
            out.append(recv.recv())
        except (EOFError, OSError, pickle.UnpicklingError):
            return out


def _like():
    return slam_state.SlamState(
        policy={"w": np.zeros((64, 64), np.float32)},
        env_state=np.zeros(8, np.int64),
        buffer=np.zeros((256, 4), np.float32),
        counts=np.zeros((2, 6), np.float32),
        key=np.zeros(2, np.uint32),
        t_slot=np.zeros((), np.int32),
    )


def test_a_checkpoint_killed_at_any_instant_is_one_whole_round(tmp_path):
    rng = random.Random(0)
    folder = tmp_path / "state"
    ctx = _forkserver()
    # how long one save takes on this machine now (rounds 1 -> 3 of a throwaway folder): the
    # kills fall anywhere within about two saves after a process's first, however slow it is
    p, recv = _start_writer(ctx, tmp_path / "timing")
    recv.recv()
    t0 = time.monotonic()
    recv.recv(), recv.recv()
    save_s = (time.monotonic() - t0) / 2
    p.kill()
    p.join(30)
    last_done = -1
    for trial in range(20):
        p, recv = _start_writer(ctx, folder)
        first = recv.recv()  # one round written by this process: it is now saving the next
        time.sleep(rng.uniform(0.0, 2.0 * save_s))
        p.kill()  # SIGKILL
        p.join(30)
        done = [first, *_rounds_sent(recv)]
        recv.close()
        last_done = max([last_done, *done])
        state, meta = slam_state.load(folder, _like())
        r = meta["round"]
        # the newest complete round: every round sent is on disk; the one in flight may be too
        assert r in (last_done, last_done + 1), (trial, r, last_done)
        last_done = r
        for leaf in (
            state.policy["w"],
            state.env_state,
            state.buffer,
            state.counts,
            state.key,
            state.t_slot,
        ):
            assert np.all(np.asarray(leaf) == r), (trial, r)  # never a mix of two rounds
        assert meta["history"]["x"] == list(range(r + 1))
        kept = sorted(p.name for p in folder.iterdir() if not p.name.startswith("."))
        # a kill between the rename and the pruning leaves one more, pruned by the next save
        assert len(kept) <= slam_state.KEEP + 1 and kept[-1] == f"round-{r:05d}"
    # every process completes at least one round before its kill, so the 20 kills fell in 20
    # different saves; the spread of the delay over two saves lets some rounds complete between
    assert last_done >= 19, last_done


def test_a_round_whose_deletion_was_killed_is_cleaned_up_by_the_next_save(tmp_path):
    """rmtree is not atomic: a kill while pruning can leave a round folder without its meta.json.
    Such a folder is not a checkpoint (load skips it) and the next save removes it."""
    folder = tmp_path / "state"
    state = _like()
    for r in range(3):
        slam_state.save(folder, r, state, {"history": {}})
    (folder / "round-00001" / "meta.json").unlink()  # round 1's deletion, killed half-way
    (folder / ".round-00000.123.del.tmp").mkdir()  # a deletion killed after its rename
    assert slam_state.latest_round(folder) == 2
    slam_state.save(folder, 3, state, {"history": {}})
    assert sorted(p.name for p in folder.iterdir()) == ["round-00002", "round-00003"]
    _, meta = slam_state.load(folder, _like())
    assert meta["round"] == 3


# a table: one row per line reads better than one item per line. Many rounds, each a fraction
# of a second: the kills fall over many saves and the rounds between them
TINY = [
    "rounds=60", "deploy_slots=10", "twin_timesteps=800", "gp_steps=3", "grid_size=8", "buffer_capacity=64",
    "motion_capacity=16", "ppo.num_envs=16", "ppo.num_steps=50", "ppo.num_minibatches=2", "ppo.num_epochs=1",
    "ppo.hidden_sizes=[16]", "scenario.num_gus=4", "scenario.num_uavs=2", "scenario.episode_length=20",
]  # fmt: skip
KILLS = 20


def _forkserver():
    """The forkserver every test here forks its children from. It imported the state module and
    the CLI's training path once (importing jaxdt starts no backend, tests/test_imports.py), so
    a child starts in milliseconds: a trial costs saves and a kill costs a resume, not an
    interpreter start. The first test to start it sets its preload; both ask for the same."""
    ctx = multiprocessing.get_context("forkserver")
    # orbax too: the checkpoint code imports it on first use, in every child otherwise
    ctx.set_forkserver_preload(
        ["jaxdt.slam", "jaxdt.cli", "jaxdt.runs", "orbax.checkpoint", "pytest"]
    )
    return ctx


def _train_args(out, name, *extra) -> list[str]:
    args = sum([["--set", s] for s in TINY], [])
    return ["train", *args, "--seeds", "2", "--out", str(out), "--name", name, *extra]


def _cache_env(xla_cache) -> dict:
    # every restart loads the programs the first process compiled, the small ones too: a kill
    # costs a restart, not a compile
    return {
        "JAX_PLATFORMS": "cpu",
        "XLA_FLAGS": os.environ.get("JAXDT_TEST_COMPILE_FLAGS", ""),
        "JAX_COMPILATION_CACHE_DIR": str(xla_cache),
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
    }


def _train_subprocess(out, name, xla_cache, *extra):
    """``python -m jaxdt train ...``: the command line itself, from a fresh interpreter."""
    env = {**os.environ, **_cache_env(xla_cache), "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "jaxdt", *_train_args(out, name, *extra)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _cli_child(argv: list[str], log: str, env: dict) -> None:
    """``jaxdt <argv>`` in this forked child: its output (stdout and stderr, in order) goes to
    ``log``, its exit code is the command's. The environment a fresh interpreter would read at
    import is set in jax's config, which the forkserver imported before it was given."""
    import atexit

    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    sys.stdout = sys.stderr = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115
    os.environ.update(env)  # XLA_FLAGS: read when the backend starts, in this child
    import threading

    import jax
    import tqdm

    # tqdm's default lock is a multiprocessing one, a semaphore a SIGKILLed child would leak
    tqdm.tqdm.set_lock(threading.RLock())

    jax.config.update("jax_platforms", env["JAX_PLATFORMS"])
    jax.config.update("jax_compilation_cache_dir", env["JAX_COMPILATION_CACHE_DIR"])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    from jaxdt import cli

    code = cli.main(argv)
    sys.stdout.flush()
    atexit._run_exitfuncs()  # a forked child skips them; the interpreter would run them
    os._exit(code)


class _Forked:
    """A ``jaxdt train`` in a child of the forkserver: poll / kill / wait / output."""

    def __init__(self, ctx, out, name, xla_cache, *extra):
        self.log = pathlib.Path(out) / f".{name}.{time.monotonic_ns()}.log"
        argv = _train_args(out, name, *extra)
        self.proc = ctx.Process(
            target=_cli_child, args=(argv, str(self.log), _cache_env(xla_cache))
        )
        self.proc.start()

    def poll(self):
        return None if self.proc.is_alive() else self.proc.exitcode

    def kill(self) -> None:
        self.proc.kill()  # SIGKILL
        self.proc.join(30)

    def wait(self, timeout: float) -> int | None:
        self.proc.join(timeout)
        return self.proc.exitcode

    def output(self) -> str:
        return self.log.read_text() if self.log.exists() else ""


def _temporaries(state) -> set[str]:
    return {p.name for p in state.glob(".round-*.tmp")} if state.is_dir() else set()


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_train_killed_at_20_instants_resumes_to_the_uninterrupted_run(tmp_path):
    """One ``jaxdt train --seeds 2`` SIGKILLed 20 times and resumed after each kill. Every kill
    waits for a save that its process begins, then strikes at once (inside that save) or, once
    that save is complete, after a random delay (between saves or inside a later one; however
    loaded the machine, every second kill lets the run advance). Each resume must continue from
    the newest complete round; the finished run must equal the uninterrupted one."""
    xla = tmp_path / "xla"
    ref = _train_subprocess(tmp_path, "ref", xla)
    out_ref = ref.communicate(timeout=600)[0]
    assert ref.returncode == 0, out_ref[-3000:]
    ctx = _forkserver()
    rng = random.Random(0)
    folder, state = tmp_path / "killed", tmp_path / "killed" / "state"
    # killed inside its first save: nothing to resume, said in one line; the run starts again
    proc, deadline = _Forked(ctx, tmp_path, "killed", xla), time.monotonic() + 300
    while not _temporaries(state):
        assert proc.poll() is None and time.monotonic() < deadline, "no first save"
        time.sleep(0.001)
    proc.kill()
    assert slam_state.latest_round(state) is None
    nothing = _Forked(ctx, tmp_path, "unused", xla, "--resume", str(folder))
    code, said = nothing.wait(120), nothing.output().strip()
    assert code == 2 and "not a resumable run folder" in said, said
    assert len(said.splitlines()) == 1 and "Traceback" not in said, said
    shutil.rmtree(folder)
    proc, kills = _Forked(ctx, tmp_path, "killed", xla), []
    for i in range(KILLS):
        before, on_disk = _temporaries(state), slam_state.latest_round(state)
        deadline = time.monotonic() + 300
        # this process has begun a save, and a complete round is already on disk
        while on_disk is None or not (_temporaries(state) - before):
            on_disk = slam_state.latest_round(state) if on_disk is None else on_disk
            if proc.poll() is not None:
                pytest.fail(f"kill {i}: the run ended before a save\n{proc.output()[-3000:]}")
            assert time.monotonic() < deadline, f"kill {i}: no save began"
            time.sleep(0.001)
        delay = 0.0
        if i % 2:  # after this save: between saves or in a later one, wherever the delay ends
            while slam_state.latest_round(state) == on_disk and proc.poll() is None:
                assert time.monotonic() < deadline, f"kill {i}: the save never completed"
                time.sleep(0.001)
            delay = rng.uniform(0.0, 0.25)
        time.sleep(delay)
        proc.kill()
        after = slam_state.latest_round(state)
        inside = bool(_temporaries(state) - before)  # a save was cut before its rename
        kills.append((delay, on_disk, after, inside))
        # the newest complete round stands: never older than before, never missing
        assert after is not None and (on_disk is None or after >= on_disk), kills
        proc = _Forked(ctx, tmp_path, "unused", xla, "--resume", str(folder))
    code, out = proc.wait(600), proc.output()
    print("kills (delay s, round on disk before, after, inside a save):", kills)  # pytest -s
    assert code == 0, out[-3000:]
    assert f"resumed after round {kills[-1][2] + 1}/60" in out, out[-3000:]
    # the kills fell inside saves and over many rounds, not at one place
    assert sum(k[3] for k in kills) >= KILLS // 4, kills
    assert len({k[2] for k in kills}) >= KILLS // 4, kills
    a = json.loads((tmp_path / "ref" / "metrics.json").read_text())
    b = json.loads((folder / "metrics.json").read_text())
    assert len(a["runs"]) == len(b["runs"]) == 2
    for ra, rb in zip(a["runs"], b["runs"], strict=True):
        assert ra["interactions"] == rb["interactions"] and len(ra["interactions"]) == 60
        for k in ("secure_throughput", "samples", "channel_error_db", "twin_return"):
            np.testing.assert_allclose(rb[k], ra[k], rtol=1e-5, atol=1e-6, err_msg=k)
    assert not (tmp_path / "unused").exists()
