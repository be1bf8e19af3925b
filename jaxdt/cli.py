"""The ``jaxdt`` command line: train, evaluate, reproduce, bench.

    jaxdt train [--config FILE.json] [--set key=value ...] [--name NAME] [--out runs]
                [--preset paper]
    jaxdt train --resume RUN [--set rounds=N]          # continue a run from its last round
    jaxdt train --distributed [--coordinator HOST:PORT --num-processes N --process-id I]
    jaxdt evaluate RUN [--slots N]
    jaxdt sweep --grid FIELD=V1,V2,... [--grid ...] [--seeds N] [--set key=value ...] [--no-cache]
    jaxdt reproduce NAME|all [--quick | --size S] [--seeds N] [--out runs]
                   [--preset paper]
    jaxdt report [--check] [--restate REF]             # results tables from docs/results/*.json
    jaxdt bench NAME [--quick]

``--set`` keys are SlamConfig fields (``rounds=4``, ``method=dt-ppo``, ``kappa=1.0``), scenario
fields as ``scenario.num_gus=20`` and PPO fields as ``ppo.num_envs=128``. Values are parsed as
JSON when they can be (numbers, true/false, lists), else kept as strings. Every key and value (and
every ``--config`` file) is checked before anything is compiled or any run folder is created:
errors exit with code 2 and one line saying what is wrong and how to fix it (an unknown key
names the closest valid one). ``python -m jaxdt`` is the same command; ``jaxdt --version``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import subprocess
import sys
import textwrap
from typing import Any

import numpy as np

from jaxdt import experiments  # names and choices only: the package imports no JAX

ROOT = pathlib.Path(__file__).resolve().parents[1]

PRESETS = ("default", "paper")  # slam.PRESETS, spelled here so that parsing imports no JAX
BENCHMARKS = (
    "env_throughput",
    "best_response",
    "twin_fit",
    "twin_step",
    "ppo_gymnax",
    "ppo_throughput",
    "scaling",
    "profile_step",
    "slam_seeds",
)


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
        if not all(parts):
            raise UsageError(f"--set {item!r}: empty key, e.g. --set scenario.num_gus=20")
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise UsageError(f"--set {item!r}: {p!r} is not a section")
        node[parts[-1]] = parse_value(value)
    return out


def read_json(path: str | pathlib.Path, what: str) -> Any:
    """Parse a JSON file; a missing, unreadable or malformed file is one line naming it (and
    the line and column of a syntax error)."""
    p = pathlib.Path(path)
    if not p.is_file():
        raise UsageError(f"{what} {str(path)!r} not found: pass an existing JSON file")
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise UsageError(
            f"{what} {str(path)!r} is not valid JSON: {e.msg} at line {e.lineno} column {e.colno}"
        ) from e
    except (OSError, UnicodeDecodeError) as e:
        raise UsageError(f"{what} {str(path)!r} cannot be read: {e}") from e


def load_config(path: str | None) -> dict:
    if path is None:
        return {}
    cfg = read_json(path, "config file")
    if not isinstance(cfg, dict):
        raise UsageError(f"config file {path!r} must hold a JSON object of SlamConfig fields")
    return cfg


def _cli_message(e: Exception) -> str:
    """A config's error as the CLI user wrote the key: ``PPOConfig.gamma`` -> ``ppo.gamma``."""
    msg = str(e).splitlines()[0] if str(e) else type(e).__name__
    owners = ("PPOConfig.", "ppo."), ("ScenarioConfig.", "scenario."), ("SlamConfig.", "")
    for owner, prefix in (*owners, ("SweepConfig.", "")):
        if msg.startswith(owner):
            return prefix + msg[len(owner) :]
    return msg


def validate_sections(raw: dict, cls: type, reserved_ppo: dict[str, str]) -> None:
    """Check a raw config dict of ``cls`` (SlamConfig or SweepConfig) level by level before it
    is built: top-level keys and types, ``scenario.*`` and ``ppo.*`` keys, types and ranges.
    ``reserved_ppo``: PPO fields the command sets itself -> what to do instead.

    Raises ``UsageError`` (one line) naming the first bad key."""
    from jaxdt import config, validation
    from jaxdt.rl import ppo

    if not isinstance(raw, dict):
        raise UsageError(f"settings must be a JSON object of {cls.__name__} fields, not {raw!r}")
    try:
        validation.check_keys("", raw, cls.__dataclass_fields__)
        validation.check_types("", cls, raw)
        config.validate_overrides(raw.get("scenario", {}), owner="scenario")
        overrides = raw.get("ppo", {})
        for key, hint in reserved_ppo.items():
            if isinstance(overrides, dict) and key in overrides:
                raise ValueError(f"ppo.{key} cannot be set here: {hint}")
        ppo.validate_overrides(overrides)
    except (ValueError, TypeError) as e:
        raise UsageError(_cli_message(e)) from e


def slam_config(raw: dict):
    """A validated ``SlamConfig`` from a raw dict, with its PPO settings built once so that
    every rule (``ppo.num_minibatches`` dividing the batch, ...) is checked before any run
    folder exists."""
    from jaxdt import slam

    reserved = {"total_timesteps": "set twin_timesteps (ideal-ppo: ideal_steps) instead"}
    validate_sections(raw, slam.SlamConfig, reserved)
    try:
        cfg = slam.SlamConfig(**raw)
        if cfg.method == "ideal-ppo":
            cfg.ideal_learner()
        else:
            cfg.ppo_config(cfg.twin_timesteps)
    except (ValueError, TypeError) as e:
        raise UsageError(_cli_message(e)) from e
    return cfg


def changed_fields(old, new, may_change: tuple[str, ...]) -> list[str]:
    """Fields (other than ``may_change``) whose values differ between two configs, compared as
    canonical JSON (what a resumed run's checkpoint compares)."""
    from jaxdt import runs

    def canon(x) -> str:
        return json.dumps(runs.to_jsonable(x), sort_keys=True)

    names = [f.name for f in dataclasses.fields(old) if f.name not in may_change]
    return [n for n in names if canon(getattr(old, n)) != canon(getattr(new, n))]


def check_mesh(pcfg, mesh) -> None:
    """The sharded batch axes must split over the devices: checked before a folder exists."""
    from jaxdt import parallel

    try:
        parallel.check_divisible("ppo.num_envs", pcfg.num_envs, mesh)
        parallel.check_divisible("ppo minibatch size", pcfg.minibatch_size, mesh)
    except ValueError as e:
        raise UsageError(str(e)) from e


def cmd_train(args) -> int:
    from jaxdt import parallel

    if args.distributed:
        try:
            parallel.initialize(
                args.coordinator,
                args.num_processes,
                args.process_id,
                heartbeat_timeout_s=args.heartbeat_timeout,
            )
        except ValueError as e:
            raise UsageError(str(e)) from e
    import jax

    from jaxdt import runs, slam

    primary = parallel.is_primary()
    # everything is validated before a run folder is created or a config is rewritten
    if args.resume:
        run = pathlib.Path(args.resume)
        if not (run / "config.json").is_file() or not slam.has_checkpoint(run / "state"):
            raise UsageError(
                f"{args.resume!r} is not a resumable run folder (needs config.json and state/)"
            )
        saved = read_json(run / "config.json", "run config")
        if not isinstance(saved, dict):
            raise UsageError(
                f"{str(run / 'config.json')!r} must hold a JSON object of SlamConfig fields"
            )
        cfg = slam_config(apply_overrides(saved, args.set or []))
        if args.preset not in (None, cfg.preset):
            raise UsageError(
                f"--resume {args.resume}: it runs preset {cfg.preset!r}; "
                "--preset cannot change on resume"
            )
        changed = changed_fields(slam_config(saved), cfg, may_change=("rounds", "log"))
        if changed:
            raise UsageError(
                f"--resume {args.resume}: only rounds and log may change on resume, not {changed}"
            )
        num_seeds = (
            read_json(run / "batch.json", "run batch").get("num_seeds", 1)
            if (run / "batch.json").is_file()
            else 1
        )
        if args.seeds not in (None, num_seeds):
            raise UsageError(
                f"--resume {args.resume}: it runs {num_seeds} seed(s); --seeds cannot change on resume"
            )
    else:
        raw = load_config(args.config)
        if args.preset is not None:  # --set preset=... still wins, as every --set does
            raw = {**raw, "preset": args.preset}
        cfg = slam_config(apply_overrides(raw, args.set or []))
        num_seeds = 1 if args.seeds is None else args.seeds
    if not isinstance(num_seeds, int) or num_seeds < 1:
        raise UsageError(f"--seeds {num_seeds}: must be an integer >= 1")
    devices = jax.devices()
    mesh = parallel.make_mesh() if len(devices) > 1 else None
    if cfg.method != "ideal-ppo":
        check_mesh(cfg.ppo_config(cfg.twin_timesteps), mesh)
    if args.resume:
        out = run
    else:
        out = runs.new_run_dir(args.out, args.name or f"train-{cfg.method}") if primary else None
    cfg = dataclasses.replace(cfg, log=cfg.log and primary)
    where = f"{len(devices)} device(s) in {jax.process_count()} process(es)"
    if primary:
        runs.write_json(out / "config.json", dataclasses.replace(cfg, log=True))
        runs.write_json(out / "batch.json", {"num_seeds": num_seeds})
        print(f"jaxdt train: {cfg.method}, {cfg.rounds} rounds on {where} -> {out}", flush=True)
    try:
        result = slam.run(
            cfg,
            num_seeds,
            progress=primary,
            mesh=mesh,
            resume=bool(args.resume),
            checkpoint_dir=None if out is None or cfg.method == "ideal-ppo" else out / "state",
        )
    except ValueError as e:  # e.g. num_envs not divisible by the device count, changed config
        raise UsageError(str(e)) from e
    checksum = float(
        sum(np.abs(np.asarray(x, np.float64)).sum() for x in jax.tree.leaves(result.policy))
    )
    print(
        f"[process {jax.process_index()}/{jax.process_count()}] policy checksum {checksum!r}",
        flush=True,
    )
    if not primary:
        return 0
    # imported once the run is done (scipy.stats and matplotlib): a resumed or killed run reaches
    # its first round without them
    from jaxdt import stats
    from jaxdt.experiments import metrics, plots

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
    gif = deployment_animation(cfg, result[0], out / "deployment.gif")
    print(
        f"wrote {out / 'config.json'}, {out / 'metrics.json'}, {fig}, {gif}, {out / 'checkpoint'}"
    )
    return 0


def deployment_animation(cfg, run, path: pathlib.Path, slots: int = 100) -> pathlib.Path:
    """A GIF of ``run``'s final policy deployed for ``slots`` real slots (fresh key)."""
    import jax

    import jaxdt
    from jaxdt import rollout
    from jaxdt.experiments import animation
    from jaxdt.rl import ppo

    env, params = jaxdt.make("SecureUAV-v0", **cfg.policy_scenario)
    pcfg = cfg.ideal_learner() if cfg.method == "ideal-ppo" else cfg.twin_learner()
    act = ppo.make_policy_act(pcfg, env, params)
    key = jax.random.PRNGKey(10_000 + cfg.seed)
    traces = rollout.deploy_traces(env, params, act, run.policy["actor"], key, slots)
    bs = (env.cfg.bs_x, env.cfg.bs_y)
    return animation.deployment_gif(
        traces, path, env.cfg.area_size, bs, np.asarray(params.world.gu_pos)
    )


def parse_grid(items: list[str]) -> dict:
    """``["jamming_power_dbm=18,24,30", "jam_scheme=fixed_jamming,mode_switching"]`` -> grid."""
    grid = {}
    for item in items:
        if "=" not in item:
            raise UsageError(
                f"--grid {item!r}: expected FIELD=V1,V2,..., e.g. --grid jamming_power_dbm=18,24,30"
            )
        name, values = item.split("=", 1)
        grid[name.strip()] = [parse_value(v.strip()) for v in values.split(",") if v.strip()]
    return grid


def cmd_sweep(args) -> int:
    import jax

    import jaxdt
    from jaxdt import parallel, runs, sweep

    if not args.grid:
        raise UsageError(
            "give at least one --grid FIELD=V1,V2,..., e.g. --grid jamming_power_dbm=18,24,30"
        )
    raw = apply_overrides({"grid": parse_grid(args.grid), "seeds": args.seeds}, args.set or [])
    reserved = {
        "total_timesteps": "set total_timesteps (top level) instead",
        "log_info_keys": "a sweep logs its own metrics",
    }
    validate_sections(raw, sweep.SweepConfig, reserved)
    from jaxdt import validation

    try:
        validation.check_keys(
            "grid", raw["grid"], jaxdt.ScenarioConfig.__dataclass_fields__, what="scenario field"
        )
        cfg = sweep.SweepConfig(**raw)
        cfg.ppo_config()
    except (ValueError, TypeError) as e:
        raise UsageError(_cli_message(e)) from e
    mesh = parallel.make_mesh() if len(jax.devices()) > 1 else None
    out = runs.new_run_dir(args.out, args.name or "sweep")
    runs.write_json(out / "config.json", cfg)
    # finished chunks are kept here: the same command, rerun after a kill, trains only the rest
    cache = None if args.no_cache else pathlib.Path(args.out) / ".cache" / "sweep"
    result = sweep.run(cfg, mesh=mesh, cache_dir=cache)
    runs.write_json(out / "sweep.json", result)
    import csv

    with open(out / "sweep.csv", "w", newline="") as f:
        w = csv.writer(f)
        names = list(cfg.grid)
        # training (last final_fraction of updates) and, with deploy_slots, the deployed policy
        cols = [(m, k, result[m]) for m in sweep.METRICS for k in ("mean", "ci95")]
        if "deployed" in result:
            cols += [
                (f"deployed_{m}", k, result["deployed"][m])
                for m in sweep.METRICS
                for k in ("mean", "ci95")
            ]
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
        raise UsageError(
            f"{args.run!r} is not a run folder (needs config.json and checkpoint/): see runs/"
        )
    cfg = slam_config(read_json(run / "config.json", "run config"))
    result = common.evaluate_run(cfg, run / "checkpoint", slots=args.slots)
    runs.write_json(run / "evaluation.json", result)
    print(json.dumps({k: v for k, v in result.items() if not isinstance(v, list)}, indent=2))
    print(f"wrote {run / 'evaluation.json'}")
    return 0


def cmd_reproduce(args) -> int:
    names = experiments.names() if args.name == "all" else [args.name]
    for n in names:
        if n not in experiments.names():
            raise UsageError(
                f"unknown experiment {n!r}; choose one of {experiments.names()} or all"
            )
    if args.seeds is not None and args.seeds < 1:
        raise UsageError(f"--seeds {args.seeds}: must be >= 1")
    if args.preset != "default" and any(n not in experiments.PRESETS for n in names):
        raise UsageError(
            f"--preset {args.preset} works for {list(experiments.PRESETS)} only "
            "(the other experiments run the default learner)"
        )
    if args.association != "per_gu" and any(n not in experiments.ASSOCIATION for n in names):
        raise UsageError(
            f"--association {args.association} works for {list(experiments.ASSOCIATION)} only "
            "(the other experiments run the paper's per-GU head)"
        )
    if args.size is not None:
        bad = [n for n in names if args.size not in experiments.SIZES.get(n, ())]
        if bad and args.name == "all":  # all: the experiments that have the size take it
            print(f"--size {args.size}: skipping {bad} (they have no such size)", flush=True)
            names = [n for n in names if n not in bad]
        elif bad:
            sizes = experiments.SIZES.get(bad[0])
            raise UsageError(
                f"--size {args.size}: {bad[0]!r} takes "
                + (f"one of {list(sizes)}" if sizes else "--quick only")
            )
        if args.quick and args.size != "quick":
            raise UsageError(f"--quick and --size {args.size}: give one")
    for n in names:
        folder = experiments.run(
            n,
            out=args.out,
            quick=args.quick,
            seeds=args.seeds,
            preset=args.preset,
            size=args.size,
            association=args.association,
        )
        print(f"[{n}] wrote {folder}", flush=True)
    return 0


def cmd_report(args) -> int:
    from jaxdt.experiments import report

    if args.restate:
        from jaxdt.experiments import restate

        if args.check:
            raise UsageError("--restate REF writes docs/RESULTS.md: not with --check")
        try:
            changed, notes = restate.write(args.restate)
        except ValueError as e:
            raise UsageError(str(e)) from e
        print(f"restated {report.RESULTS_MD} ({changed} lines changed); left as they were:")
        for n in notes:
            print(f"  {n}")
    try:
        return report.main(check_only=args.check, root=report.ROOT)
    except ValueError as e:  # a document without its markers
        raise UsageError(str(e)) from e


def cmd_bench(args) -> int:
    if args.name not in BENCHMARKS:
        raise UsageError(f"unknown benchmark {args.name!r}; choose one of {list(BENCHMARKS)}")
    script = ROOT / "benchmarks" / f"{args.name}.py"
    if not script.is_file():
        raise UsageError(f"benchmark script {script} is missing from this checkout")
    cmd = [sys.executable, str(script)] + (["--quick"] if args.quick else [])
    return subprocess.call(cmd, cwd=ROOT)


def version() -> str:
    """The installed distribution's version, else the source tree's ``jaxdt.__version__``."""
    from importlib import metadata

    try:
        return metadata.version("jaxdt")
    except metadata.PackageNotFoundError:
        import jaxdt

        return jaxdt.__version__


def _wrapped(label: str, names: list[str], width: int = 100) -> str:
    """``label`` then the comma-separated ``names``, wrapped with a hanging indent."""
    return textwrap.fill(
        ", ".join(names), width, initial_indent=f"  {label:<11}", subsequent_indent=" " * 13
    )


def set_keys_help() -> str:
    """The ``--set`` keys of ``train``: SlamConfig fields, ``scenario.`` ScenarioConfig fields
    and ``ppo.`` PPOConfig fields (read from the dataclasses, so the list cannot go stale)."""
    from jaxdt import slam
    from jaxdt.config import ScenarioConfig
    from jaxdt.rl.ppo import PPOConfig

    top = [f for f in slam.SlamConfig.__dataclass_fields__ if f not in ("scenario", "ppo")]
    return "\n".join(
        [
            "--set keys (values are JSON: 4, 0.5, true, [64, 64]; anything else is a string):",
            _wrapped("top level:", sorted(top)),
            _wrapped("scenario.", [f"scenario.{f}" for f in ScenarioConfig.__dataclass_fields__]),
            _wrapped(
                "ppo.",
                [f"ppo.{f}" for f in PPOConfig.__dataclass_fields__ if f != "total_timesteps"],
            ),
            f"  method is one of {list(slam.METHODS)}.",
        ]
    )


def _train_epilog() -> str:
    return set_keys_help() + textwrap.dedent(
        """

        examples:
          jaxdt train --set rounds=4 --set scenario.num_gus=20 --set ppo.num_envs=128
          jaxdt train --config my_run.json --set method=dt-ppo --name baseline
          jaxdt train --resume runs/train-dt-rppo --set rounds=10
        """
    )


def _sweep_epilog() -> str:
    from jaxdt import sweep
    from jaxdt.config import ScenarioConfig
    from jaxdt.rl.ppo import PPOConfig

    static = set(sweep.STATIC_FIELDS) - set(sweep.PADDED)
    grid = [f for f in ScenarioConfig.__dataclass_fields__ if f not in static]
    top = [
        f for f in sweep.SweepConfig.__dataclass_fields__ if f not in ("grid", "scenario", "ppo")
    ]
    ppo_keys = [
        f"ppo.{f}"
        for f in PPOConfig.__dataclass_fields__
        if f not in ("total_timesteps", "log_info_keys")
    ]
    return "\n".join(
        [
            "--grid fields (scenario fields a sweep can vary in one compile):",
            _wrapped("", grid),
            "--set keys (values are JSON, as for jaxdt train):",
            _wrapped("top level:", sorted(top)),
            "  scenario.  scenario.<field> for any ScenarioConfig field (see jaxdt train --help)",
            _wrapped("ppo.", ppo_keys),
            "",
            "a killed sweep loses at most the chunk in flight: the runs are trained chunk_runs at a",
            "time (default: --seeds), every finished chunk is kept under OUT/.cache/sweep/, and the",
            "same command run again trains only the chunks not yet there (--no-cache: keep none).",
            "",
            "examples:",
            "  jaxdt sweep --grid jamming_power_dbm=18,24,30 --seeds 3",
            "  jaxdt sweep --grid num_gus=10,20,30 --grid jam_scheme=fixed_jamming,no_jamming \\",
            "              --set total_timesteps=50000 --set deploy_slots=200",
        ]
    )


def _reproduce_epilog() -> str:
    return "\n".join(
        [
            "experiments:",
            _wrapped("", [*experiments.names(), "all"]),
            "a stopped reproduction resumes from the runs it cached under OUT/.cache",
            "",
            "examples:",
            "  jaxdt reproduce convergence --quick",
            "  jaxdt reproduce all --seeds 5 --out runs",
            "  jaxdt reproduce schemes --size medium --seeds 16   # as docs/results was run",
            "  jaxdt reproduce convergence --size medium --association max_weight",
        ]
    )


_BENCH_EPILOG = "\n".join(
    [
        "benchmarks:",
        _wrapped("", list(BENCHMARKS)),
        "",
        "examples:",
        "  jaxdt bench env_throughput --quick",
        "  jaxdt bench ppo_throughput",
    ]
)

_REPORT_EPILOG = """examples:
  jaxdt report            # after copying a run's summary JSON to docs/results/
  jaxdt report --check    # what CI runs: exit 1 when a committed table disagrees with its JSON
  jaxdt report --restate HEAD   # after a rerun: the discussion's "m ± h" follow their JSON too
"""

_EVALUATE_EPILOG = """examples:
  jaxdt evaluate runs/train-dt-rppo
  jaxdt evaluate runs/train-dt-ppo-2 --slots 1000
"""

_MAIN_EPILOG = """commands: train, evaluate, sweep, reproduce, report, bench (jaxdt COMMAND --help)

examples:
  jaxdt train --set rounds=4
  jaxdt reproduce convergence --quick
"""


class _Parser(argparse.ArgumentParser):
    """Argparse with one-line errors (exit code 2, like every other jaxdt error) and epilogs
    built only when help is shown (they import the config classes, which plain runs of
    ``bench`` or ``reproduce`` do not need)."""

    def __init__(self, *args, epilog_fn=None, **kwargs):
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)
        self.epilog_fn = epilog_fn

    def format_help(self) -> str:
        if self.epilog_fn is not None:
            self.epilog = self.epilog_fn()
        return super().format_help()

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(
        prog="jaxdt",
        description="DT-SLAM for UAV-assisted secure communications",
        epilog=_MAIN_EPILOG,
    )
    ap.add_argument("--version", action="version", version=f"jaxdt {version()}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    t = sub.add_parser(
        "train",
        help="run DT-SLAM (default: DT-RPPO on the paper scenario)",
        epilog_fn=_train_epilog,
    )
    t.add_argument("--config", help="JSON file of SlamConfig fields")
    t.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a setting (repeatable; keys below)",
    )
    t.add_argument("--name", help="run folder name (default train-<method>)")
    t.add_argument("--out", default="runs", help="parent folder of run folders")
    t.add_argument(
        "--preset",
        choices=PRESETS,
        default=None,
        help="learner settings: default (this project's) or paper (Table I's); default: default",
    )
    t.add_argument(
        "--resume", metavar="RUN", help="continue RUN (a run folder) after its last finished round"
    )
    t.add_argument(
        "--seeds",
        type=int,
        default=None,
        metavar="S",
        help="run seeds seed..seed+S-1 as one batched program (per-seed metrics, mean ± 95%% CI)",
    )
    d = t.add_argument_group("several processes / hosts (jax.distributed; see docs/SCALING.md)")
    d.add_argument("--distributed", action="store_true", help="join a multi-process run")
    d.add_argument(
        "--coordinator", help="HOST:PORT of process 0 (default $JAXDT_COORDINATOR_ADDRESS)"
    )
    d.add_argument(
        "--num-processes", type=int, help="processes in the run (default $JAXDT_NUM_PROCESSES)"
    )
    d.add_argument(
        "--process-id", type=int, help="this process, 0..N-1 (default $JAXDT_PROCESS_ID)"
    )
    d.add_argument(
        "--heartbeat-timeout",
        type=int,
        default=30,
        metavar="S",
        help="seconds after which a silent peer fails the run (default 30)",
    )
    t.set_defaults(fn=cmd_train)
    e = sub.add_parser(
        "evaluate",
        help="evaluate a trained run's policy in the real environment",
        epilog=_EVALUATE_EPILOG,
    )
    e.add_argument("run", help="a run folder, e.g. runs/train-dt-rppo")
    e.add_argument("--slots", type=int, default=200, help="real slots to deploy (default 200)")
    e.set_defaults(fn=cmd_evaluate)
    w = sub.add_parser(
        "sweep",
        help="train PPO on a grid of scenarios x seeds in one compiled program",
        epilog_fn=_sweep_epilog,
    )
    w.add_argument(
        "--grid",
        action="append",
        metavar="FIELD=V1,V2",
        help="a scenario field and its values (repeatable)",
    )
    w.add_argument("--seeds", type=int, default=3)
    w.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="SweepConfig fields: total_timesteps=..., scenario.num_uavs=..., ppo.num_envs=...",
    )
    w.add_argument("--name", help="run folder name (default sweep)")
    w.add_argument("--out", default="runs", help="parent folder of run folders and of .cache/")
    w.add_argument(
        "--no-cache",
        action="store_true",
        help="keep no finished chunks under OUT/.cache/sweep/ and reuse none (default: keep, reuse)",
    )
    w.set_defaults(fn=cmd_sweep)
    r = sub.add_parser(
        "reproduce", help="reproduce a figure of the paper (or all)", epilog_fn=_reproduce_epilog
    )
    r.add_argument("name", metavar="NAME", help="an experiment (listed below) or all")
    r.add_argument("--quick", action="store_true", help="CI-sized run (= --size quick)")
    r.add_argument(
        "--size",
        choices=("quick", "medium", "full", "long"),
        default=None,
        help="a named size: convergence, kappa, num-gus, jamming-power and the scheme figures "
        "take quick, medium (the "
        "size docs/results was run at) or full; stackelberg quick, full or long (more, shorter "
        "phases); default full",
    )
    r.add_argument("--seeds", type=int, default=None)
    r.add_argument("--out", default="runs")
    r.add_argument(
        "--preset",
        choices=PRESETS,
        default="default",
        help="learner settings of the DT methods and Ideal PPO: default or paper (Table I's); "
        "convergence only, written to OUT/convergence-paper[-quick]",
    )
    r.add_argument(
        "--association",
        choices=experiments.ASSOCIATIONS_OF,
        default="per_gu",
        help="ScenarioConfig.association of every method or scheme: per_gu (the paper's, "
        "default), schedule or max_weight (a rule schedules, docs/MODEL.md [I-26]); convergence "
        "and the scheme figures only, written to OUT/NAME-max-weight[-SIZE]",
    )
    r.set_defaults(fn=cmd_reproduce)
    p = sub.add_parser(
        "report",
        help="write the results tables of README.md and docs/RESULTS.md from docs/results/*.json",
        epilog=_REPORT_EPILOG,
    )
    p.add_argument(
        "--check",
        action="store_true",
        help="write nothing; list every table that disagrees with its JSON (exit 1 if any)",
    )
    p.add_argument(
        "--restate",
        metavar="REF",
        help="first carry each 'm ± h' of docs/RESULTS.md's discussion from docs/results at git "
        "REF to the same place of the current files; list those it cannot",
    )
    p.set_defaults(fn=cmd_report)
    b = sub.add_parser("bench", help="run a benchmark script", epilog=_BENCH_EPILOG)
    b.add_argument("name", metavar="NAME", help="a benchmark (listed below)")
    b.add_argument("--quick", action="store_true", help="CI-sized run")
    b.set_defaults(fn=cmd_bench)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Run one command; -> its exit code (2 for any usage error, printed as one line).

    Argparse's own exits (``--help``, ``--version``, a malformed command line) are returned as
    codes too, so an in-process caller gets an int either way."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as e:
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    try:
        return args.fn(args)
    except UsageError as e:
        print(f"jaxdt {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
