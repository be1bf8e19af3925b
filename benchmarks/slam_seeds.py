"""DT-SLAM seeds batched in one program vs the same seeds run one after another.

    python benchmarks/slam_seeds.py            # default scenario and --quick size (long)
    python benchmarks/slam_seeds.py --quick    # the --quick size only (CI-sized smoke run)
    python benchmarks/slam_seeds.py --size default --seeds 1,4,16 --rounds 2 --max-sequential 2

For S = 1, 4, 16, 64 seeds: wall time per round (the first round, which compiles, and the mean
of the later, warm rounds) and in total, per phase (deploy = real-env sampler + fusion buffer,
fit = GP refits + demand posterior, train = the twin's PPO), and cores busy (process CPU time /
wall time), for ``slam.run(cfg, num_seeds=S)`` against S single-seed runs in the same process.
Sequential runs are measured for S <= --max-sequential seeds and extrapolated linearly beyond
(every seed runs the same compiled program on the same shapes, so each costs the same); the
JSON marks which. Writes ``benchmarks/results/slam_seeds[_quick|_default].json`` and ``.png``.

Every finished measurement (one sequential seed, one batch) is kept in
``benchmarks/results/.slam_seeds-<size>-<rounds>.partial.json`` as it ends: a killed run started
again with the same arguments measures only what it had not finished (a kill costs the piece in
flight; the machine's load at each piece is recorded).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import sys
import time

import jax
import numpy as np

from jaxdt import slam
from jaxdt.slam import algorithm

ROOT = pathlib.Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"

# a table: one row per line reads better than one item per line
SIZES = {
    # the --quick size of the experiments (jaxdt/experiments/convergence.py)
    "quick": dict(rounds=4, deploy_slots=30, twin_timesteps=3200, gp_steps=10, grid_size=16,
                  ppo={"num_envs": 32, "num_steps": 50, "num_minibatches": 4}, log=False),
    # SlamConfig's defaults (the paper scenario, 60k twin steps per round)
    "default": dict(rounds=3, log=False),
}  # fmt: skip


def timed(fn):
    """-> (result, wall s, cores busy = process CPU s / wall s)."""
    c0, t0 = time.process_time(), time.perf_counter()
    out = fn()
    wall = time.perf_counter() - t0
    return out, wall, (time.process_time() - c0) / wall


def phases(result) -> dict:
    """Per-phase seconds: the first round (compiles) and the mean warm round."""
    t = {k: np.asarray(v, float) for k, v in result.timings.items()}
    return {
        "first_round": {k: float(v[0]) for k, v in t.items()},
        "warm_round": {
            k: float(v[1:].mean()) if len(v) > 1 else float("nan") for k, v in t.items()
        },
    }


def _pieces(size: str, rounds: int | None) -> tuple[pathlib.Path, dict]:
    path = OUT / f".slam_seeds-{size}-{rounds or 'default'}.partial.json"
    return path, (json.loads(path.read_text()) if path.is_file() else {})


def _keep(path: pathlib.Path, pieces: dict, name: str, value: dict) -> dict:
    pieces[name] = {**value, "load_avg_1min": os.getloadavg()[0]}
    OUT.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(pieces, indent=1))
    os.replace(tmp, path)  # atomic: a kill never leaves half a file
    return pieces[name]


def measure(size: str, seeds: list[int], max_sequential: int, rounds: int | None = None) -> dict:
    config = {**SIZES[size], **({} if rounds is None else {"rounds": rounds})}
    cfg = slam.SlamConfig(**config)
    path, pieces = _pieces(size, rounds)
    rows = []
    seq_runs = []
    for s in range(max(1, min(max_sequential, max(seeds)))):
        name = f"sequential-{s}"
        if name not in pieces:
            # the first sequential seed pays the compile, as a user's first run would
            if s == 0:
                algorithm._CACHE.clear()
            res, wall, busy = timed(lambda s=s: slam.run(slam.SlamConfig(**{**config, "seed": s})))
            _keep(
                path, pieces, name, {"seed": s, "wall_s": wall, "cores_busy": busy, **phases(res)}
            )
        seq_runs.append(pieces[name])
        print(
            f"[{size}] sequential seed {s}: {pieces[name]['wall_s']:7.1f} s "
            f"(cores busy {pieces[name]['cores_busy']:.2f})",
            flush=True,
        )
    seq_warm = (
        float(np.mean([r["wall_s"] for r in seq_runs[1:]]))
        if len(seq_runs) > 1
        else seq_runs[0]["wall_s"]
    )
    for n in seeds:
        name = f"batched-{n}"
        if name not in pieces:
            algorithm._CACHE.clear()  # each batch pays its own compile
            res, wall, busy = timed(lambda n=n: slam.run(cfg, num_seeds=n))
            _keep(path, pieces, name, {"wall_s": wall, "cores_busy": busy, **phases(res)})
        piece = pieces[name]
        wall, busy = piece["wall_s"], piece["cores_busy"]
        measured = min(n, len(seq_runs))
        # one compile (the first sequential run) + warm runs for the other seeds
        seq_total = seq_runs[0]["wall_s"] + (n - 1) * seq_warm
        seq_total_measured = sum(r["wall_s"] for r in seq_runs[:measured])
        row = {
            "seeds": n,
            "batched_wall_s": wall,
            "batched_cores_busy": busy,
            "first_round": piece["first_round"],
            "warm_round": piece["warm_round"],
            "load_avg_1min": piece["load_avg_1min"],
            "sequential_wall_s": seq_total if n > measured else seq_total_measured,
            "sequential_measured_seeds": measured,
            "sequential_extrapolated": n > measured,
        }
        row["speedup"] = row["sequential_wall_s"] / wall
        rows.append(row)
        print(
            f"[{size}] {n:3d} seeds: batched {wall:7.1f} s (cores busy {busy:.2f}), sequential "
            f"{row['sequential_wall_s']:7.1f} s{' (extrapolated)' if row['sequential_extrapolated'] else ''} "
            f"-> {row['speedup']:.2f}x; warm round {row['warm_round']}",
            flush=True,
        )
    return {"size": size, "config": config, "sequential_runs": seq_runs, "rows": rows}


def plot(results: list[dict], path: pathlib.Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.5 * len(results), 4))
    axes = fig.subplots(1, len(results), squeeze=False)[0]
    for ax, r in zip(axes, results, strict=True):
        s = [row["seeds"] for row in r["rows"]]
        ax.plot(
            s, [row["batched_wall_s"] for row in r["rows"]], "o-", label="batched (one program)"
        )
        ax.plot(
            s,
            [row["sequential_wall_s"] for row in r["rows"]],
            "s--",
            label="one seed after another",
        )
        ax.set(
            xscale="log",
            yscale="log",
            xlabel="seeds",
            ylabel="wall time, whole run (s)",
            title=f"DT-SLAM, {r['size']} size, {r['config'].get('rounds')} rounds",
        )
        ax.set_xticks(s, [str(x) for x in s])
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="the --quick size only")
    ap.add_argument("--seeds", default="1,4,16,64")
    ap.add_argument("--max-sequential", type=int, default=4)
    ap.add_argument("--size", choices=sorted(SIZES), help="one size only (default: both)")
    ap.add_argument("--rounds", type=int, help="DT-SLAM rounds per run (default: the size's)")
    args = ap.parse_args()
    seeds = [int(x) for x in args.seeds.split(",")]
    sizes = ["quick"] if args.quick else [args.size] if args.size else ["quick", "default"]
    res = {
        "command": "python benchmarks/slam_seeds.py " + " ".join(sys.argv[1:]),
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "devices": str(jax.devices()),
        },
        "jax": jax.__version__,
        "load_avg_1min": os.getloadavg()[0],
        "results": [measure(size, seeds, args.max_sequential, args.rounds) for size in sizes],
    }
    OUT.mkdir(parents=True, exist_ok=True)
    name = "slam_seeds" + ("" if len(sizes) > 1 else f"_{sizes[0]}")
    (OUT / f"{name}.json").write_text(json.dumps(res, indent=2))
    plot(res["results"], OUT / f"{name}.png")
    print(f"wrote {OUT / name}.json and .png")


if __name__ == "__main__":
    main()
