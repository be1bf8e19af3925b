"""Where the test suite's time goes: per test file, its pytest time and its programs' tracing,
lowering and XLA compile time (in-process programs; subprocesses are not logged).

    .venv/bin/python benchmarks/suite_profile.py                  # the whole suite, as `make test`
    .venv/bin/python benchmarks/suite_profile.py tests/test_slam.py   # some files
    .venv/bin/python benchmarks/suite_profile.py --logs DIR --durations LOG --commit SHA

It runs pytest with a fresh XLA cache and ``JAXDT_TEST_COMPILE_LOG`` set (tests/conftest.py
then logs every traced, lowered and compiled program with its test) and ``--durations=0``, then
sums both per file. Writes benchmarks/results/suite_profile.json and suite_profile.png.
The suite is the work of its two workers: its wall time is about the sum of its tests' times
over the worker count, so a file's share of that sum is its share of the wall time.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import pathlib
import platform
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time

import matplotlib.figure

from jaxdt import provenance

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
PHASES = ("trace", "lower", "compile")
# a compile the persistent XLA cache answered takes milliseconds; real compiles of the suite's
# small programs take a second or more
BIG_COMPILE_S = 1.0
DURATION = re.compile(r"^\s*([0-9.]+)s (setup|call|teardown)\s+(tests/[^:\s]+)::")


def make_test_options() -> list[str]:
    """pytest's options in the Makefile's ``test`` recipe (workers, distribution, timeout), read
    from it so that the profile runs the suite as ``make test`` does."""
    recipe = ROOT.joinpath("Makefile").read_text().split("\ntest:", 1)[1].split("\n")[1]
    words = shlex.split(recipe)
    return words[words.index("pytest") + 1 : -1]  # the last word is the test folder


def run_suite(files: list[str], logs: pathlib.Path, xla_cache: pathlib.Path) -> tuple[str, float]:
    env = {
        **os.environ,
        "JAX_PLATFORMS": "cpu",
        "JAXDT_TEST_COMPILE_LOG": str(logs),
        "JAX_COMPILATION_CACHE_DIR": str(xla_cache),
    }
    cmd = [sys.executable, "-m", "pytest", *make_test_options(), "--durations=0",
           "-p", "no:cacheprovider", *(files or ["tests"])]  # fmt: skip
    start = time.monotonic()
    out = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.monotonic() - start
    if out.returncode != 0:
        sys.exit(
            f"pytest failed (exit {out.returncode}):\n{out.stdout[-3000:]}{out.stderr[-2000:]}"
        )
    return out.stdout, wall


def summarise(logs: pathlib.Path, durations: str) -> dict:
    """-> per file: test seconds, in-process trace/lower/compile seconds, big compiles."""
    files: dict = collections.defaultdict(lambda: collections.Counter())
    for line in durations.splitlines():
        m = DURATION.match(line)
        if m:
            files[m.group(3)]["test_s"] += float(m.group(1))
    funs: dict = collections.defaultdict(lambda: [0, 0.0])
    for path in logs.glob("*.jsonl"):
        for line in path.read_text().splitlines():
            row = json.loads(line)
            f = row["test"].split("::")[0]
            files[f][f"{row['phase']}_s"] += row["s"]
            if row["phase"] == "compile" and row["s"] > BIG_COMPILE_S:
                files[f]["big_compiles"] += 1
                funs[row["fun"]][0] += 1
                funs[row["fun"]][1] += row["s"]
    per_file = {
        f: {k: round(v, 1) for k, v in c.items()}
        for f, c in sorted(files.items(), key=lambda kv: -kv[1]["test_s"])
        if f.startswith("tests/")
    }
    totals = collections.Counter()
    for c in per_file.values():
        totals.update(c)
    return {
        "files": per_file,
        "totals": {k: round(v, 1) for k, v in totals.items()},
        "big_compiles_by_function": {
            k: {"count": c, "s": round(s, 1)}
            for k, (c, s) in sorted(funs.items(), key=lambda kv: -kv[1][1])
        },
    }


def plot(summary: dict, path: pathlib.Path, top: int = 20) -> None:
    files = list(summary["files"].items())[:top]
    fig = matplotlib.figure.Figure(figsize=(9, 0.35 * len(files) + 1.5))
    ax = fig.subplots()
    names = [f.removeprefix("tests/") for f, _ in files]
    y = range(len(files))
    left = [0.0] * len(files)
    for phase, color in zip(PHASES, ("tab:blue", "tab:orange", "tab:red"), strict=True):
        vals = [c.get(f"{phase}_s", 0.0) for _, c in files]
        ax.barh(y, vals, left=left, color=color, label=f"{phase} (in-process programs)")
        left = [a + b for a, b in zip(left, vals, strict=True)]
    rest = [max(c.get("test_s", 0.0) - done, 0.0) for (_, c), done in zip(files, left, strict=True)]
    ax.barh(y, rest, left=left, color="0.75", label="the rest (running, subprocesses, Python)")
    ax.set_yticks(list(y), names, fontsize=8)
    ax.invert_yaxis()
    ax.set(
        xlabel="seconds of test time (setup + call + teardown)", title="Where the suite's time goes"
    )
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*", help="test files (default: the whole suite)")
    ap.add_argument("--logs", help="summarise this JSONL folder of an earlier run instead")
    ap.add_argument("--durations", help="with --logs: that run's pytest output (--durations=0)")
    ap.add_argument("--commit", help="with --logs: the commit that run tested (not this checkout)")
    args = ap.parse_args(argv)
    if args.logs:
        logs, durations = pathlib.Path(args.logs), pathlib.Path(args.durations).read_text()
        said = re.findall(r" passed.* in ([0-9.]+)s", durations)  # pytest's own wall time
        wall = float(said[-1]) if said else None
    else:
        tmp = pathlib.Path(tempfile.mkdtemp(prefix="suite_profile-"))
        logs = tmp / "logs"
        durations, wall = run_suite(args.files, logs, tmp / "xla")
    summary = summarise(logs, durations)
    summary.update(
        files_run=args.files or ["tests"],
        pytest_wall_s=None if wall is None else round(wall, 1),
        machine={"cpus": os.cpu_count(), "platform": platform.platform()},
        # an earlier run's logs describe its commit, which the caller names
        **({"commit": args.commit or "unknown"} if args.logs else provenance.provenance()),
    )
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "suite_profile.json").write_text(json.dumps(summary, indent=1) + "\n")
    plot(summary, RESULTS / "suite_profile.png")
    t = summary["totals"]
    print(f"test time {t.get('test_s', 0):.0f} s; in-process trace {t.get('trace_s', 0):.0f} s, "
          f"lower {t.get('lower_s', 0):.0f} s, compile {t.get('compile_s', 0):.0f} s")  # fmt: skip
    for f, c in list(summary["files"].items())[:15]:
        print(f"  {c.get('test_s', 0):7.1f} s  {f}")
    if not args.logs:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
