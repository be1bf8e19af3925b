"""Test-session setup: two host CPU devices, so sharded code is tested on a real 2-device mesh.

Must run before JAX starts its backend (pytest imports conftest first). Unsharded code still runs
on device 0 exactly as before.
"""

import os

os.environ.setdefault("MPLBACKEND", "Agg")  # no display in tests; the library forces no backend

# The suite's programs are tiny, so its time goes to compiling them, not running them: LLVM's
# optimisation is turned off for the tests (the same HLO and XLA passes; only the machine code is
# less optimised; docs/PERFORMANCE.md has what it saves). The suite compares results within
# itself, never with numbers of optimised builds, so nothing it checks depends on the level;
# `JAXDT_TEST_XLA_OPT=full make test` runs it at XLA's default. Subprocesses that set their own
# XLA_FLAGS add JAXDT_TEST_COMPILE_FLAGS to them.
COMPILE_FLAGS = (
    ""
    if os.environ.get("JAXDT_TEST_XLA_OPT") == "full"
    else "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
)
os.environ["JAXDT_TEST_COMPILE_FLAGS"] = COMPILE_FLAGS
flags = os.environ.get("XLA_FLAGS", "")
if "xla_force_host_platform_device_count" not in flags:
    flags = f"{flags} --xla_force_host_platform_device_count=2"
if COMPILE_FLAGS and "xla_backend_optimization_level" not in flags:
    flags = f"{flags} {COMPILE_FLAGS}"
os.environ["XLA_FLAGS"] = flags.strip()

# One persistent XLA compilation cache for the session, its xdist workers and the subprocesses
# the tests start (they inherit the environment): tests that build the same small programs (the
# CLI runs, the kill-and-resume tests, the notebooks) compile each once. A cache read that fails
# (say, an entry cut short by a killed writer) is a warning and a fresh compile in jax, never a
# wrong program: entries are keyed by the HLO, the compile options and the jax/jaxlib versions.
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR", os.path.join(_ROOT, ".pytest_cache", "jax-compilation")
)
# every program, however quick to compile: a test process or subprocess otherwise recompiles the
# hundred-odd small programs (eager ops, little jits) that every run of the package builds
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")

# The long test files first, longest first (their measured totals), so that neither worker is
# left with a long file at the end: `make test` runs xdist with --no-loadscope-reorder, which
# hands files out in this order (xdist would otherwise order them by number of tests); a serial
# run (`pytest tests`) follows it too. Order only: every file still runs.
_LONG_FIRST = (
    "test_faults.py",
    "test_sweep.py",
    "test_slam.py",
    "test_convergence.py",
    "test_distributed.py",
    "test_kappa.py",
    "test_notebooks.py",
    "test_stackelberg.py",
    "test_schemes.py",
    "test_jamming.py",
    "test_env.py",
    "test_heads.py",
    "test_twin.py",
    "test_gpr.py",
    "test_parallel.py",
    "test_evaluation.py",
    "test_checkpoint.py",
    "test_ppo.py",
    "test_parity.py",
    "test_rollout.py",
)


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(_LONG_FIRST)}
    # a stable sort: the order within a file is kept
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


# Where the suite's compile time goes: `JAXDT_TEST_COMPILE_LOG=DIR make test` writes one JSON
# line per traced, lowered or compiled program (its test, phase, function and seconds; a compile
# that the persistent cache answered is a short one) to DIR/<pid>.jsonl, for
# benchmarks/suite_profile.py to sum. In-process programs only: subprocesses are not logged.
_COMPILE_LOG = os.environ.get("JAXDT_TEST_COMPILE_LOG")
_CURRENT = {"test": "<collection>"}


def pytest_runtest_logstart(nodeid, location):
    _CURRENT["test"] = nodeid


if _COMPILE_LOG:
    import json

    import jax

    os.makedirs(_COMPILE_LOG, exist_ok=True)
    _LOG_FILE = open(os.path.join(_COMPILE_LOG, f"{os.getpid()}.jsonl"), "a", buffering=1)  # noqa: SIM115
    _PHASES = {
        "/jax/core/compile/jaxpr_trace_duration": "trace",
        "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
        "/jax/core/compile/backend_compile_duration": "compile",
    }

    def _log_duration(event, duration, **kwargs):
        if event in _PHASES:
            row = {"test": _CURRENT["test"], "phase": _PHASES[event], "s": duration}
            _LOG_FILE.write(json.dumps({**row, "fun": kwargs.get("fun_name", "")}) + "\n")

    jax.monitoring.register_event_duration_secs_listener(_log_duration)
