"""Where a result came from: the code's commit and the library versions, stamped into result JSON.

A committed number is only checkable against the code and libraries that produced it, so every
result file records ``commit`` (git HEAD of the checkout jaxdt is imported from, with ``dirty``
when tracked files differ from it), ``versions`` of the numerical stack, the Python version, the
``machine`` (its CPU: a trained run's numbers are reproducible on one kind only), and the run's
``config``, ``seeds`` and ``wall_s`` (``stamp``). Nothing here needs git: outside a
checkout (an installed wheel) or without a git binary, the commit is ``"unknown"``.

``model_fingerprint`` is the other half of a cached result's identity: a hash of the source files
that decide a run's numbers, so that a cache (``experiments.common.cached``, the chunks of
``jaxdt.sweep``) never serves numbers of changed model code.
"""

from __future__ import annotations

import functools
import hashlib
import os
import pathlib
import platform
import subprocess
from importlib import metadata
from typing import Any

PACKAGES = ("jax", "jaxlib", "flax", "optax", "tinygp", "distrax", "numpy", "scipy")

# the checkout jaxdt is imported from (jaxdt/..); only trusted if git says it is a repo's top level
ROOT = pathlib.Path(__file__).resolve().parents[1]


# the modules whose code decides a run's numbers, relative to the package (jaxdt/); a cached result
# is reused only while they are unchanged. The experiments' own code (deployment, seeds, sweeps,
# the held-out evaluation, the statistics of the claims) counts too; only plots.py, which draws
# cached numbers and never computes them, is left out so that restyling a figure keeps the cache.
# tests/test_imports.py checks that everything these modules import is either here or in
# DECIDES_NO_NUMBER.
# a table: one row per line reads better than one item per line
MODEL_CODE = (
    "__init__.py", "config.py", "physics.py", "rng.py", "spaces.py", "registry.py", "rollout.py", "slam",
    "sweep.py", "parallel.py", "evaluation.py", "stats.py", "envs", "rl", "twin", "experiments",
)  # fmt: skip
NOT_MODEL_CODE = ("experiments/plots.py",)
# imported by the model code, but computing none of its numbers: figures, these stamps, run
# folders and JSON, the configs' error messages
DECIDES_NO_NUMBER = ("experiments/plots.py", "provenance.py", "runs.py", "validation.py")


def model_files() -> list[str]:
    """The files of MODEL_CODE less NOT_MODEL_CODE, relative to the package, in hashing order."""
    pkg = pathlib.Path(__file__).resolve().parent
    out = []
    for part in MODEL_CODE:
        for f in sorted((pkg / part).rglob("*.py")) if (pkg / part).is_dir() else [pkg / part]:
            if f.relative_to(pkg).as_posix() not in NOT_MODEL_CODE:
                out.append(f.relative_to(pkg).as_posix())
    return out


@functools.cache  # once per process: call it at import, when the code it describes was just read
def model_fingerprint() -> str:
    """sha256 of the source files that decide a run's numbers (the model, twin and learners)."""
    pkg = pathlib.Path(__file__).resolve().parent
    h = hashlib.sha256()
    for rel in model_files():
        h.update(rel.encode() + b"\0" + (pkg / rel).read_bytes())
    return h.hexdigest()[:16]


def cache_key(what: Any, fingerprint: str | None = None) -> str:
    """A cache entry's name: sha256 of ``repr(what)`` under the model code's fingerprint (this
    process's unless given), so an entry is never reused after the model changed."""
    fp = model_fingerprint() if fingerprint is None else fingerprint
    return hashlib.sha256(f"{fp}|{what!r}".encode()).hexdigest()[:24]


def _git(*args: str, cwd: pathlib.Path = ROOT) -> str | None:
    """``git args`` in ``cwd`` -> stripped stdout, or None when git is missing or fails."""
    try:
        done = subprocess.run(
            ["git", *args], cwd=cwd, capture_output=True, text=True, timeout=10, check=True
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip()


def git_state(root: pathlib.Path = ROOT) -> dict:
    """``{"commit": HEAD sha or "unknown", "dirty": bool or None}`` of the checkout at ``root``.

    Only a checkout whose top level is ``root`` counts: a jaxdt installed into a virtual
    environment that itself lies inside some git repository must not report that repository's
    commit. dirty: tracked files modified against HEAD (untracked files, such as run outputs,
    do not count); None when the commit is unknown.
    """
    top = _git("rev-parse", "--show-toplevel", cwd=root)
    if top is None or pathlib.Path(top).resolve() != pathlib.Path(root).resolve():
        return {"commit": "unknown", "dirty": None}
    commit = _git("rev-parse", "HEAD", cwd=root)
    if not commit:
        return {"commit": "unknown", "dirty": None}
    status = _git("status", "--porcelain", "--untracked-files=no", cwd=root)
    return {"commit": commit, "dirty": None if status is None else bool(status)}


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


@functools.cache  # installed versions do not change within a process
def versions() -> dict[str, str | None]:
    """``{package: installed version or None}`` for ``PACKAGES`` (importlib.metadata, no import)."""
    return {name: _version(name) for name in PACKAGES}


# x86 vector extensions, widest first: XLA's CPU compiler targets the widest the host has
_SIMD = ("amx_tile", "avx512f", "avx2", "avx", "sse4_2")


def _cpuinfo(path: str = "/proc/cpuinfo") -> dict[str, str]:
    """The first processor's ``key: value`` lines of ``path`` ({} where there is none)."""
    try:
        text = pathlib.Path(path).read_text()
    except OSError:
        return {}
    out: dict[str, str] = {}
    for line in text.split("\n\n")[0].splitlines():
        key, _, value = line.partition(":")
        out.setdefault(key.strip(), value.strip())
    return out


@functools.cache  # the machine does not change within a process
def machine(cpuinfo: str = "/proc/cpuinfo") -> dict[str, Any]:
    """``{"cpu", "simd", "cores", "platform", "xla_flags"}`` of this machine.

    A trained run's per-seed numbers are reproducible on one kind of machine only: float
    rounding differs between CPUs (in the kernels that libraries such as XLA's matrix-product
    backend pick at run time for the CPU) and training amplifies it (docs/RESULTS.md,
    "Reproducibility across machines"), so a result file says which CPU produced it.
    ``simd``: the widest x86 vector extension of the CPU (``_SIMD``), or the architecture
    (``platform.machine()``) on another kind of CPU.
    """
    info = _cpuinfo(cpuinfo)
    flags = set(info.get("flags", "").split())
    simd = next((f for f in _SIMD if f in flags), None)
    name = info.get("model name") or platform.processor() or platform.machine()
    if "cpu family" in info:  # a VM's model name can be generic; the family names the generation
        vendor, model = info.get("vendor_id", "?"), info.get("model", "?")
        name += f" ({vendor} family {info['cpu family']} model {model})"
    return {
        "cpu": name,
        "simd": simd or platform.machine(),
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }


def provenance(root: pathlib.Path = ROOT) -> dict:
    """``{"commit", "dirty", "versions": {jax, jaxlib, flax, optax, tinygp, distrax, numpy, scipy},
    "python", "jaxdt", "machine": machine()}``: read fresh for the commit (a long run may outlive a
    commit)."""
    return {
        **git_state(root),
        "versions": dict(versions()),
        "python": platform.python_version(),
        "jaxdt": _version("jaxdt"),
        "machine": dict(machine()),
    }


def stamp(result: dict, config: Any, seeds: Any, wall_s: float, root: pathlib.Path = ROOT) -> dict:
    """A copy of ``result`` with ``provenance()`` and the run's ``config`` (a dataclass, dict or
    anything ``runs.to_jsonable`` takes), ``seeds`` (a count or list) and ``wall_s`` (seconds)
    added; the stamp's keys win over same-named keys of ``result``."""
    from jaxdt import runs

    return {
        **result,
        **provenance(root),
        "config": runs.to_jsonable(config),
        "seeds": runs.to_jsonable(seeds),
        "wall_s": float(wall_s),
    }
