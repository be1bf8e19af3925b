"""The ``jaxdt`` command line: train, evaluate, reproduce, bench.

    jaxdt train [--config FILE.json] [--set key=value ...] [--name NAME] [--out runs]
    jaxdt train --resume RUN [--set rounds=N]          # continue a run from its last round
    jaxdt train --distributed [--coordinator HOST:PORT --num-processes N --process-id I]
    jaxdt evaluate RUN [--slots N]
    jaxdt sweep --grid FIELD=V1,V2,... [--grid ...] [--seeds N] [--set key=value ...]  (e.g. --set deploy_slots=200)
    jaxdt reproduce NAME|all [--quick] [--seeds N] [--out runs] [--cached-only]
    jaxdt bench NAME [--quick]

``--set`` keys are SlamConfig fields (``rounds=4``, ``method=dt-ppo``, ``kappa=1.0``), scenario
fields as ``scenario.num_gus=20`` and PPO fields as ``ppo.num_envs=128``. Values are parsed as
JSON when they can be (numbers, true/false, lists), else kept as strings. Errors exit with code 2
and one line saying what is wrong and how to fix it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import subprocess
import sys
from typing import Any

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
BENCHMARKS = ("env_throughput", "best_response", "twin_fit", "twin_step", "ppo_gymnax", "ppo_throughput", "scaling", "profile_step")


class UsageError(Exception):
    """A user mistake: printed as one line, exit code 2."""


def parse_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def apply_overrides(base: dict, sets: list[str]) -> dict:
    """``["rounds=4", "scenario.num_gus=20"]`` -> nested dict updates of ``base``."""
    out = json.loads(json.dumps(base))
    for item in sets:
        if "=" not in item:
            raise UsageError(f"--set {item!r}: expected key=value, e.g. --set rounds=4")
        key, value = item.split("=", 1)
        parts = key.strip().split(".")
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise UsageError(f"--set {item!r}: {p!r} is not a section")
        node[parts[-1]] = parse_value(value)
    return out


def load_config(path: str | None) -> dict:
    if path is None:
        return {}
    p = pathlib.Path(path)
    if not p.is_file():
        raise UsageError(f"config file {path!r} not found: pass an existing JSON file to --config")
    try:
        cfg = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise UsageError(f"config file {path!r} is not valid JSON ({e.msg} at line {e.lineno})") from e
    if not isinstance(cfg, dict):
        raise UsageError(f"config file {path!r} must hold a JSON object of SlamConfig fields")
    return cfg


def slam_config(raw: dict):
    from jaxdt.slam import SlamConfig

    fields = set(SlamConfig.__dataclass_fields__)
    unknown = set(raw) - fields
    if unknown:
        raise UsageError(f"unknown setting(s) {sorted(unknown)}; valid: {sorted(fields)}")
    try:
        return SlamConfig(**raw)
    except (ValueError, TypeError) as e:
        raise UsageError(str(e)) from e


def cmd_train(args) -> int:
    from jaxdt import parallel

    if args.distributed:
        try:
            parallel.initialize(args.coordinator, args.num_processes, args.process_id,
                                heartbeat_timeout_s=args.heartbeat_timeout)  # fmt: skip
        except ValueError as e:
            raise UsageError(str(e)) from e
    import jax

    from jaxdt import runs, slam, stats
    from jaxdt.experiments import plots

    primary = parallel.is_primary()
    if args.resume:
        run = pathlib.Path(args.resume)
        if not (run / "config.json").is_file() or not slam.has_checkpoint(run / "state"):
            raise UsageError(f"{args.resume!r} is not a resumable run folder (needs config.json and state/)")
        raw = apply_overrides(json.loads((run / "config.json").read_text()), args.set or [])
        cfg = slam_config(raw)
        out = run
    else:
        cfg = slam_config(apply_overrides(load_config(args.config), args.set or []))
        out = runs.new_run_dir(args.out, args.name or f"train-{cfg.method}") if primary else None
    cfg = dataclasses.replace(cfg, log=cfg.log and primary)
    devices = jax.devices()
    mesh = parallel.make_mesh() if len(devices) > 1 else None
    where = f"{len(devices)} device(s) in {jax.process_count()} process(es)"
    if primary:
        runs.write_json(out / "config.json", dataclasses.replace(cfg, log=True))
        print(f"jaxdt train: {cfg.method}, {cfg.rounds} rounds on {where} -> {out}", flush=True)
    try:
        result = slam.run(cfg, args.seeds, progress=primary, mesh=mesh, resume=bool(args.resume),
                          checkpoint_dir=None if out is None or cfg.method == "ideal-ppo" else out / "state")  # fmt: skip
    except ValueError as e:  # e.g. num_envs not divisible by the device count, changed config
        raise UsageError(str(e)) from e
    checksum = float(sum(np.abs(np.asarray(x, np.float64)).sum() for x in jax.tree.leaves(result.policy)))
    print(f"[process {jax.process_index()}/{jax.process_count()}] policy checksum {checksum!r}", flush=True)
    if not primary:
        return 0
    from jaxdt.experiments import metrics

    per_seed = [r.history | {"summary": metrics.summary(r.history)} for r in result.runs()]
    finals = [h["summary"]["final_secure_throughput"] for h in per_seed]
    mean, half = stats.mean_ci(finals)
    body = per_seed[0] if len(per_seed) == 1 else {"seeds": result.seeds, "runs": per_seed}
    body["final_secure_throughput"] = {"mean": float(mean), "ci95": float(half), "n": len(finals)}
    runs.write_json(out / "metrics.json", body)
    runs.save_params(out / "checkpoint", result.policy if len(result) > 1 else result[0].policy)
    fig = plots.training_curves([r.history for r in result.runs()], out / "training.png")
    ci = "" if len(finals) == 1 else f" ± {half:.3f} (95% CI, {len(finals)} seeds)"
    print(f"final real secure throughput {mean:.3f}{ci} Mbit/slot")
    print(f"wrote {out / 'config.json'}, {out / 'metrics.json'}, {fig}, {out / 'checkpoint'}")
    return 0


def parse_grid(items: list[str]) -> dict:
    """``["jamming_power_dbm=18,24,30", "jam_scheme=fixed_jamming,mode_switching"]`` -> grid."""
    grid = {}
    for item in items:
        if "=" not in item:
            raise UsageError(f"--grid {item!r}: expected FIELD=V1,V2,..., e.g. --grid jamming_power_dbm=18,24,30")
        name, values = item.split("=", 1)
        grid[name.strip()] = [parse_value(v.strip()) for v in values.split(",") if v.strip()]
    return grid


def cmd_sweep(args) -> int:
    import jax

    from jaxdt import parallel, runs, sweep

    if not args.grid:
        raise UsageError("give at least one --grid FIELD=V1,V2,..., e.g. --grid jamming_power_dbm=18,24,30")
    raw = apply_overrides({"grid": parse_grid(args.grid), "seeds": args.seeds}, args.set or [])
    fields = set(sweep.SweepConfig.__dataclass_fields__)
    if set(raw) - fields:
        raise UsageError(f"unknown setting(s) {sorted(set(raw) - fields)}; valid: {sorted(fields)}")
    try:
        cfg = sweep.SweepConfig(**raw)
    except (ValueError, TypeError) as e:
        raise UsageError(str(e)) from e
    mesh = parallel.make_mesh() if len(jax.devices()) > 1 else None
    out = runs.new_run_dir(args.out, args.name or "sweep")
    runs.write_json(out / "config.json", cfg)
    result = sweep.run(cfg, mesh=mesh)
    runs.write_json(out / "sweep.json", result)
    import csv

    with open(out / "sweep.csv", "w", newline="") as f:
        w = csv.writer(f)
        names = list(cfg.grid)
        # training (last final_fraction of updates) and, with deploy_slots, the deployed final policy
        cols = [(m, k, result[m]) for m in sweep.METRICS for k in ("mean", "ci95")]
        if "deployed" in result:
            cols += [(f"deployed_{m}", k, result["deployed"][m]) for m in sweep.METRICS for k in ("mean", "ci95")]
        w.writerow(names + [f"{m}_{k}" for m, k, _ in cols])
        for i, p in enumerate(result["points"]):
            w.writerow([p[n] for n in names] + [stats[k][i] for _, k, stats in cols])
    from jaxdt.experiments import plots

    fig = plots.sweep_figure(result, out / "sweep.png")
    print(f"wrote {out / 'sweep.json'}, {out / 'sweep.csv'}, {fig}")
    return 0


def cmd_evaluate(args) -> int:
    from jaxdt import runs
    from jaxdt.experiments import common

    run = pathlib.Path(args.run)
    if not (run / "config.json").is_file() or not (run / "checkpoint").exists():
        raise UsageError(f"{args.run!r} is not a run folder (needs config.json and checkpoint/): see runs/")
    cfg = slam_config(json.loads((run / "config.json").read_text()))
    result = common.evaluate_run(cfg, run / "checkpoint", slots=args.slots)
    runs.write_json(run / "evaluation.json", result)
    print(json.dumps({k: v for k, v in result.items() if not isinstance(v, list)}, indent=2))
    print(f"wrote {run / 'evaluation.json'}")
    return 0


def cmd_reproduce(args) -> int:
    from jaxdt import experiments

    names = experiments.names() if args.name == "all" else [args.name]
    for n in names:
        if n not in experiments.names():
            raise UsageError(f"unknown experiment {n!r}; choose one of {experiments.names()} or all")
    if args.seeds is not None and args.seeds < 1:
        raise UsageError(f"--seeds {args.seeds}: must be >= 1")
    if args.cached_only and any(n not in experiments.CACHED for n in names):
        raise UsageError(f"--cached-only works for {list(experiments.CACHED)} only (they cache each run)")
    for n in names:
        folder = experiments.run(n, out=args.out, quick=args.quick, seeds=args.seeds, cached_only=args.cached_only)
        print(f"[{n}] wrote {folder}", flush=True)
    return 0


def cmd_bench(args) -> int:
    if args.name not in BENCHMARKS:
        raise UsageError(f"unknown benchmark {args.name!r}; choose one of {list(BENCHMARKS)}")
    script = ROOT / "benchmarks" / f"{args.name}.py"
    if not script.is_file():
        raise UsageError(f"benchmark script {script} is missing from this checkout")
    cmd = [sys.executable, str(script)] + (["--quick"] if args.quick else [])
    return subprocess.call(cmd, cwd=ROOT)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="jaxdt", description="DT-SLAM for UAV-assisted secure communications")
    sub = ap.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="run DT-SLAM (default: DT-RPPO on the paper scenario)")
    t.add_argument("--config", help="JSON file of SlamConfig fields")
    t.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a setting (repeatable)")
    t.add_argument("--name", help="run folder name (default train-<method>)")
    t.add_argument("--out", default="runs", help="parent folder of run folders")
    t.add_argument("--resume", metavar="RUN", help="continue RUN (a run folder) after its last finished round")
    t.add_argument("--seeds", type=int, default=1, metavar="S",
                   help="run seeds seed..seed+S-1 as one batched program (per-seed metrics, mean ± 95%% CI)")
    d = t.add_argument_group("several processes / hosts (jax.distributed; see docs/SCALING.md)")
    d.add_argument("--distributed", action="store_true", help="join a multi-process run")
    d.add_argument("--coordinator", help="HOST:PORT of process 0 (default $JAXDT_COORDINATOR_ADDRESS)")
    d.add_argument("--num-processes", type=int, help="processes in the run (default $JAXDT_NUM_PROCESSES)")
    d.add_argument("--process-id", type=int, help="this process, 0..N-1 (default $JAXDT_PROCESS_ID)")
    d.add_argument("--heartbeat-timeout", type=int, default=30, metavar="S",
                   help="seconds after which a silent peer fails the run (default 30)")
    t.set_defaults(fn=cmd_train)
    e = sub.add_parser("evaluate", help="evaluate a trained run's policy in the real environment")
    e.add_argument("run", help="a run folder, e.g. runs/train-dt-rppo")
    e.add_argument("--slots", type=int, default=200)
    e.set_defaults(fn=cmd_evaluate)
    w = sub.add_parser("sweep", help="train PPO on a grid of scenarios x seeds in one compiled program")
    w.add_argument("--grid", action="append", metavar="FIELD=V1,V2", help="a scenario field and its values (repeatable)")
    w.add_argument("--seeds", type=int, default=3)
    w.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="SweepConfig fields: total_timesteps=..., scenario.num_uavs=..., ppo.num_envs=...")
    w.add_argument("--name", help="run folder name (default sweep)")
    w.add_argument("--out", default="runs")
    w.set_defaults(fn=cmd_sweep)
    r = sub.add_parser("reproduce", help="reproduce a figure of the paper (or all)")
    r.add_argument("name")
    r.add_argument("--quick", action="store_true", help="CI-sized run")
    r.add_argument("--seeds", type=int, default=None)
    r.add_argument("--out", default="runs")
    r.add_argument("--cached-only", action="store_true",
                   help="num-gus: assemble the figure from the DT-SLAM runs already cached under OUT/.cache "
                        "(trains none; the Ideal PPO sweeps, minutes, run if not cached)")
    r.set_defaults(fn=cmd_reproduce)
    b = sub.add_parser("bench", help="run a benchmark script")
    b.add_argument("name")
    b.add_argument("--quick", action="store_true")
    b.set_defaults(fn=cmd_bench)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except UsageError as e:
        print(f"jaxdt {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
