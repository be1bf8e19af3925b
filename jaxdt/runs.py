"""Run folders ``runs/<name>/``: resolved config, metrics, checkpoints and figures."""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import tempfile
import time
from typing import Any

import jax
import numpy as np


def new_run_dir(root: str | pathlib.Path, name: str) -> pathlib.Path:
    """``root/name``, or ``root/name-2``, ``-3``, ... if it exists (never overwrite a run)."""
    root = pathlib.Path(root)
    path = root / name
    k = 2
    while path.exists():
        path = root / f"{name}-{k}"
        k += 1
    path.mkdir(parents=True)
    return path


def to_jsonable(x: Any) -> Any:
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return to_jsonable(dataclasses.asdict(x))
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, (np.generic,)):
        return x.item()
    if hasattr(x, "tolist") and hasattr(x, "shape"):
        return np.asarray(x).tolist()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def write_text_atomic(path: pathlib.Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and ``os.replace``: a reader (another
    process of a distributed run reading ``config.json`` while the primary rewrites it) sees the
    old file or the new one, and a killed writer leaves no half-written file."""
    path = pathlib.Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)  # atomic on POSIX and Windows within one file system
    except BaseException:
        os.unlink(tmp)
        raise


def write_bytes_atomic(path: pathlib.Path, data: bytes) -> None:
    """``write_text_atomic`` for bytes, made durable too: the temporary file is fsynced before
    ``os.replace`` (and the directory after it, where the OS allows), so a file that exists under
    its final name holds all of ``data`` even after a crash of the machine (cache entries)."""
    path = pathlib.Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
    try:  # the rename itself survives a power cut once the directory is synced (POSIX only)
        dir_fd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dir_fd)
    except OSError:
        pass
    finally:
        os.close(dir_fd)


def write_json(path: pathlib.Path, obj: Any) -> None:
    """``obj`` as indented JSON (``to_jsonable``), written atomically (``write_text_atomic``)."""
    write_text_atomic(path, json.dumps(to_jsonable(obj), indent=2))


def save_params(path: pathlib.Path, params: Any) -> pathlib.Path:
    """Save a pytree of arrays with orbax (a checkpoint directory)."""
    from jaxdt.rl.checkpoint import checkpointer

    path = pathlib.Path(path).resolve()
    ckpt = checkpointer()
    # NumPy leaves: orbax refuses host-local jax.Arrays once jax.distributed is initialised
    ckpt.save(path, jax.tree.map(np.asarray, jax.device_get(params)), force=True)
    ckpt.wait_until_finished()
    return path


def load_params(path: pathlib.Path, like: Any) -> Any:
    """Restore a pytree saved by ``save_params`` into the structure of ``like``."""
    from jaxdt.rl.checkpoint import checkpointer

    return checkpointer().restore(pathlib.Path(path).resolve(), like)


def stamp() -> str:
    return time.strftime("%Y%m%d-%H%M%S")
