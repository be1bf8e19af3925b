"""Faults: a DT-SLAM run killed at any instant resumes from its last complete round, exactly.

Two levels. The checkpoint writer itself is killed (SIGKILL) at 20 random instants while it
saves round after round: every time, what is on disk loads as ONE round, arrays and metadata
alike. Then a real ``jaxdt train`` is killed in the middle of a save and resumed: its finished
run equals the uninterrupted one.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from jaxdt.slam import state as slam_state

# A writer that saves round r's state (every leaf = r) and metadata (history of r + 1 entries)
# for r = 0, 1, 2, ...; it prints r once round r is complete on disk.
_WRITER = textwrap.dedent(
    """
    import sys
    import numpy as np
    from jaxdt.slam import state as st

    folder = sys.argv[1]
    start = 0 if st.latest_round(folder) is None else st.latest_round(folder) + 1
    for r in range(start, 100_000):
        s = st.SlamState(policy={"w": np.full((64, 64), r, np.float32)}, env_state=np.full(8, r),
                         buffer=np.full((256, 4), r, np.float32), counts=np.full((2, 6), r, np.float32),
                         key=np.full(2, r, np.uint32), t_slot=np.asarray(r, np.int32))
        st.save(folder, r, s, {"history": {"x": list(range(r + 1))}})
        print(r, flush=True)
    """
)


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
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "XLA_FLAGS": ""}
    last_done = -1
    for trial in range(20):
        p = subprocess.Popen(
            [sys.executable, "-c", _WRITER, str(folder)], stdout=subprocess.PIPE, text=True, env=env
        )
        first = p.stdout.readline()  # one round written by this process: it is now saving the next
        assert first.strip(), "the writer died before it saved anything"
        time.sleep(rng.uniform(0.0, 0.4))
        p.send_signal(signal.SIGKILL)
        out = first + p.stdout.read()
        p.wait(30)
        done = [int(x) for x in out.split()]
        last_done = max([last_done, *done])
        state, meta = slam_state.load(folder, _like())
        r = meta["round"]
        # the newest complete round: every round printed is on disk; the one in flight may be too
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
    assert last_done >= 20  # the kills fell across many saves, not one


# a table: one row per line reads better than one item per line
TINY = [
    "rounds=3", "deploy_slots=10", "twin_timesteps=800", "gp_steps=3", "grid_size=8", "buffer_capacity=64",
    "motion_capacity=16", "ppo.num_envs=16", "ppo.num_steps=50", "ppo.num_minibatches=2", "ppo.num_epochs=1",
    "ppo.hidden_sizes=[16]", "scenario.num_gus=4", "scenario.num_uavs=2", "scenario.episode_length=20",
]  # fmt: skip


def _train(out, name, *extra):
    args = sum([["--set", s] for s in TINY], [])
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "XLA_FLAGS": "", "PYTHONUNBUFFERED": "1"}
    cmd = [
        sys.executable,
        "-m",
        "jaxdt",
        "train",
        *args,
        "--seeds",
        "2",
        "--out",
        str(out),
        "--name",
        name,
        *extra,
    ]
    return subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


@pytest.mark.slow
def test_train_killed_inside_a_save_resumes_to_the_uninterrupted_run(tmp_path):
    ref = _train(tmp_path, "ref")
    run = _train(tmp_path, "killed")
    state = tmp_path / "killed" / "state"
    deadline = time.monotonic() + 600
    # kill as soon as the second round's save has begun (its temporary directory exists)
    while not list(state.glob(".round-00001.*.tmp")):
        assert run.poll() is None, run.stdout.read()[-3000:]
        assert time.monotonic() < deadline, "the second round's save never began"
        time.sleep(0.01)
    run.send_signal(signal.SIGKILL)
    run.wait(30)
    assert slam_state.latest_round(state) in (0, 1)
    again = _train(tmp_path, "unused", "--resume", str(tmp_path / "killed"))
    out_again = again.communicate(timeout=600)[0]
    assert again.returncode == 0, out_again[-3000:]
    assert "resumed after round" in out_again
    out_ref = ref.communicate(timeout=600)[0]
    assert ref.returncode == 0, out_ref[-3000:]
    a = json.loads((tmp_path / "ref" / "metrics.json").read_text())
    b = json.loads((tmp_path / "killed" / "metrics.json").read_text())
    assert len(a["runs"]) == len(b["runs"]) == 2
    for ra, rb in zip(a["runs"], b["runs"], strict=True):
        assert ra["interactions"] == rb["interactions"]
        for k in ("secure_throughput", "samples", "channel_error_db", "twin_return"):
            np.testing.assert_allclose(rb[k], ra[k], rtol=1e-5, atol=1e-6, err_msg=k)
    assert not (tmp_path / "unused").exists()
