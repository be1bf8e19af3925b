"""DT-SLAM's state between rounds, and its crash-safe checkpoints.

Everything a round needs from the previous one is ``SlamState`` (arrays with a leading run
axis [S, ...]) plus a small host-side part: the round index, the history and the channel GP's
float64 warm start (exact in JSON). A checkpoint of round r is ONE directory ``round-<r>``
holding both (orbax arrays + ``meta.json``), written under a temporary name and renamed into
place once complete: a kill at any instant leaves the previous round's directory intact and at
most a stray temporary, never a mix of two rounds. The newest two rounds are kept.
"""

from __future__ import annotations

import json
import os
import pathlib
import re
import shutil
import tempfile
import time
from typing import Any

import jax
import numpy as np
from flax import struct

from jaxdt.rl import checkpoint as ckpt
from jaxdt.twin import gpr

_ROUND = re.compile(r"^round-(\d{5})$")
KEEP = 2


@struct.dataclass
class SlamState:
    """The arrays of S runs after a round (leading axis S on every leaf).

    policy: {"actor", "critic"} network parameters; env_state: the real env's EnvState;
    buffer: FusionBuffer of ChannelSamples [S, C, ...]; counts: [S, 2, Q] packets and slots
    observed per GU; key: [S, 2] each run's PRNG key; t_slot: [S] int32 real slots so far.
    """

    policy: Any
    env_state: Any
    buffer: Any
    counts: jax.Array
    key: jax.Array
    t_slot: jax.Array


def _rounds(folder: pathlib.Path) -> list[int]:
    if not folder.is_dir():
        return []
    found = []
    for p in folder.iterdir():
        m = _ROUND.match(p.name)
        if m and (p / "meta.json").is_file() and (p / "arrays").is_dir():
            found.append(int(m.group(1)))
    return sorted(found)


def latest_round(folder) -> int | None:
    """The newest complete checkpoint's round index in ``folder`` (None if there is none)."""
    r = _rounds(pathlib.Path(folder))
    return r[-1] if r else None


def has_checkpoint(folder) -> bool:
    return latest_round(folder) is not None


def warm_to_json(warm) -> dict | None:
    if warm is None:
        return None
    params, x_scale, y_std = warm
    as_list = lambda a: np.asarray(a, np.float64).tolist()  # noqa: E731  (repr is exact)
    return {
        "amplitude": as_list(params.amplitude),
        "length_scale": as_list(params.length_scale),
        "noise": as_list(params.noise),
        "x_scale": as_list(x_scale),
        "y_std": as_list(y_std),
    }


def warm_from_json(w: dict | None):
    if w is None:
        return None
    f64 = lambda v: np.asarray(v, np.float64)  # noqa: E731
    return (
        gpr.GPParams(f64(w["amplitude"]), f64(w["length_scale"]), f64(w["noise"])),
        f64(w["x_scale"]),
        f64(w["y_std"]),
    )


def _discard(path: pathlib.Path) -> None:
    """Delete a round folder by renaming it to a temporary first: rmtree is not atomic, and a kill
    in the middle of it must leave a name the next save cleans up, not a half-deleted round."""
    trash = path.with_name(f".{path.name}.{os.getpid()}.{time.monotonic_ns()}.del.tmp")
    os.rename(path, trash)
    shutil.rmtree(trash, ignore_errors=True)


def save(folder, round_index: int, state: SlamState, meta: dict) -> pathlib.Path:
    """Write round ``round_index``'s checkpoint atomically; drop all but the newest ``KEEP``.

    meta: JSON-able dict (the round, history, warm start as ``warm_to_json``, config).
    """
    folder = pathlib.Path(folder).resolve()
    folder.mkdir(parents=True, exist_ok=True)
    final = folder / f"round-{round_index:05d}"
    tmp = pathlib.Path(tempfile.mkdtemp(dir=folder, prefix=f".{final.name}.", suffix=".tmp"))
    ckpt.save(tmp / "arrays", state)
    with open(tmp / "meta.json", "w") as f:
        json.dump({**meta, "round": round_index}, f)
        f.flush()
        os.fsync(f.fileno())
    if final.exists():  # a rerun of a round that was already saved: replace it whole
        _discard(final)
    # the commit point: before it the old checkpoint stands, after it this one
    os.rename(tmp, final)
    keep = set(_rounds(folder)[-KEEP:])
    for p in list(folder.iterdir()):  # rounds beyond KEEP, and any a killed deletion left half-gone
        m = _ROUND.match(p.name)
        if m and int(m.group(1)) < round_index and int(m.group(1)) not in keep:
            _discard(p)
    for stray in folder.glob(".round-*.tmp"):  # temporaries of killed saves and deletions
        shutil.rmtree(stray, ignore_errors=True)
    return final


def load(folder, like: SlamState) -> tuple[SlamState, dict]:
    """The newest complete checkpoint: (arrays in ``like``'s structure, meta)."""
    folder = pathlib.Path(folder).resolve()
    r = latest_round(folder)
    if r is None:
        raise FileNotFoundError(f"no DT-SLAM checkpoint in {folder}")
    path = folder / f"round-{r:05d}"
    meta = json.loads((path / "meta.json").read_text())
    return ckpt.restore(path / "arrays", like), meta


__all__ = [
    "KEEP",
    "SlamState",
    "has_checkpoint",
    "latest_round",
    "load",
    "save",
    "warm_from_json",
    "warm_to_json",
]
