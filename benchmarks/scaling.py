"""Scale-out: 1 vs 2 host devices, 1 vs 2 processes, and a sweep in one compile vs separate runs.

    python benchmarks/scaling.py            # full run (~11 min on 2 cores)
    python benchmarks/scaling.py --quick    # smoke run

Measures, in one run on the same machine (ratios are what matter: machines are noisy):
  * env stepping (SecureUAV-v0, random valid actions) with the batch on 1 device vs sharded over
    2 host devices (``XLA_FLAGS=--xla_force_host_platform_device_count=2``: two logical devices
    on the same cores);
  * PPO training (``make_train(mesh=...)``, envs and minibatches sharded, gradients all-reduced
    by XLA) on 1 vs 2 devices, same global batch;
  * the same training in 2 processes of 1 device each (``jax.distributed`` on 127.0.0.1, gloo
    collectives) vs 1 process of 1 device;
  * one device per core: 1 device pinned to 1 core vs 2 devices on 2 cores (``taskset``), env
    stepping and training, each in its own process. Here a second device brings its own core, as
    on a machine with more cores or a second GPU; in the rows above it shares the 2 cores that one
    device already mostly keeps busy;
  * a 16-scenario sweep (``jaxdt.sweep``: 16 runs in one compiled program) vs 16 separate runs,
    each compiling its own program as a separate ``jaxdt`` process would (measured on 4, the
    per-run cost x 16) and vs the 16 runs one after another reusing one compile.
Writes ``benchmarks/results/scaling.json`` and ``.png``.
"""

from __future__ import annotations

import os
import sys

if "--worker" not in sys.argv:
    os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")

import argparse  # noqa: E402
import json  # noqa: E402
import pathlib  # noqa: E402
import platform  # noqa: E402
import shutil  # noqa: E402
import socket  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"
sys.path.insert(0, str(ROOT / "benchmarks"))  # env_throughput: imported lazily (it imports jax)


def train_config(quick: bool):
    from jaxdt.rl import ppo

    num_envs = 32 if quick else 256
    return ppo.PPOConfig(
        total_timesteps=num_envs * 50 * 4,
        num_envs=num_envs,
        num_steps=50,
        num_minibatches=4,
        hidden_sizes=(128, 128),
        anneal_lr=False,
    )


def time_training(mesh, quick: bool, updates: int) -> tuple[float, float]:
    """(env steps/s of PPO training (rollout + updates), compile excluded, best of 2; cores
    busy: process CPU time over wall time of the timed calls, all threads counted)."""
    import env_throughput  # its timing loop (best_of)
    import jax

    import jaxdt
    from jaxdt.rl import ppo

    env, params = jaxdt.make("SecureUAV-v0")
    cfg = train_config(quick)
    train = ppo.make_train(cfg, env, params, mesh=mesh)
    runner = train.init(jax.random.PRNGKey(0))
    runner, _ = train.run(runner, updates)  # compile + warm-up
    jax.block_until_ready(runner.train.params)
    best, cores = env_throughput.best_of(
        lambda: jax.block_until_ready(train.run(runner, updates)), 2
    )
    return updates * cfg.batch_size / best, cores


def time_env(devices, num_envs: int, steps: int) -> tuple[float, float]:
    """(env steps/s, cores busy), as ``time_training``."""
    import env_throughput  # the same measurement as benchmarks/env_throughput.py

    import jaxdt

    env, params = jaxdt.make("SecureUAV-v0")
    return env_throughput.time_jax_and_cores(env, params, num_envs, steps, devices, repeats=2)


def worker(args) -> None:
    """One process of the 2-process measurement (launched by ``main``)."""
    from jaxdt import parallel

    parallel.initialize(
        f"127.0.0.1:{args.port}", args.num_processes, args.process_id, heartbeat_timeout_s=60
    )
    rate, _ = time_training(parallel.make_mesh(), args.quick, args.updates)
    if parallel.is_primary():
        print(json.dumps({"train_steps_per_s": rate}), flush=True)


def two_processes(quick: bool, updates: int) -> float:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {
        **os.environ,
        "XLA_FLAGS": "--xla_force_host_platform_device_count=1",
        "JAX_PLATFORMS": "cpu",
    }
    cmd = [
        sys.executable,
        __file__,
        "--worker",
        "--port",
        str(port),
        "--num-processes",
        "2",
        "--updates",
        str(updates),
    ] + (["--quick"] if quick else [])
    procs = [
        subprocess.Popen(cmd + ["--process-id", str(i)], env=env, stdout=subprocess.PIPE, text=True)
        for i in range(2)
    ]
    outs = [p.communicate(timeout=900)[0] for p in procs]
    if any(p.returncode for p in procs):
        raise RuntimeError(f"2-process run failed: {outs}")
    line = [x for x in outs[0].splitlines() if x.startswith("{")][-1]
    return json.loads(line)["train_steps_per_s"]


def core_worker(args) -> None:
    """One process of the per-core measurement: env stepping and training on all of its devices."""
    import jax

    from jaxdt import parallel

    n_env, steps = env_size(args.quick)
    env_rate, env_busy = time_env(jax.devices(), n_env, steps)
    train_rate, train_busy = time_training(parallel.make_mesh(), args.quick, args.updates)
    print(
        json.dumps(
            {
                "devices": len(jax.devices()),
                "cores": sorted(os.sched_getaffinity(0)),
                "env": env_rate,
                "env_cores_busy": env_busy,
                "train": train_rate,
                "train_cores_busy": train_busy,
            }
        ),
        flush=True,
    )


def per_core(quick: bool, updates: int, rounds: int = 2) -> dict:
    """1 device on 1 core vs 2 devices on 2 cores, each a fresh process under ``taskset`` (XLA
    sizes its thread pools from the process's CPU affinity, so the pinned device runs on one
    thread). Alternated ``rounds`` times; the best of each kind is kept (machines are noisy)."""
    if (
        not hasattr(os, "sched_getaffinity")
        or {0, 1} - os.sched_getaffinity(0)
        or not shutil.which("taskset")
    ):
        return {"skipped": "needs Linux CPU affinity, cores 0 and 1, and taskset"}
    runs: dict[int, list[dict]] = {1: [], 2: []}
    for _ in range(rounds):
        for devices, cores in ((1, "0"), (2, "0,1")):
            env = {
                **os.environ,
                "JAX_PLATFORMS": "cpu",
                "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}",
            }
            cmd = [
                "taskset",
                "-c",
                cores,
                sys.executable,
                __file__,
                "--core-worker",
                "--updates",
                str(updates),
            ] + (["--quick"] if quick else [])
            out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1800)
            if out.returncode:
                raise RuntimeError(
                    f"per-core worker ({devices} devices on cores {cores}) failed:\n{out.stderr[-2000:]}"
                )
            runs[devices].append(
                json.loads([x for x in out.stdout.splitlines() if x.startswith("{")][-1])
            )
    best = {d: {k: max(r[k] for r in runs[d]) for k in ("env", "train")} for d in runs}
    return {
        "runs": runs,
        "num_envs": env_size(quick)[0],
        "train_num_envs": train_config(quick).num_envs,
        "env": {
            "one_core_one_device": best[1]["env"],
            "two_cores_two_devices": best[2]["env"],
            "speedup": best[2]["env"] / best[1]["env"],
        },
        "train": {
            "one_core_one_device": best[1]["train"],
            "two_cores_two_devices": best[2]["train"],
            "speedup": best[2]["train"] / best[1]["train"],
        },
    }


def env_size(quick: bool) -> tuple[int, int]:
    """(num_envs, steps) of the env-stepping rows."""
    return (256, 20) if quick else (4096, 50)


def sweep_vs_separate(quick: bool) -> dict:
    import jax

    from jaxdt import sweep
    from jaxdt.rl import ppo

    powers = [18.0 + 12.0 * i / 15 for i in range(16)]
    cfg = sweep.SweepConfig(
        grid={"jamming_power_dbm": powers},
        seeds=1,
        chunk_runs=16,  # all 16 runs in one program (by default a sweep trains seeds=1 at a time)
        total_timesteps=16 * 50 * (2 if quick else 10),
        ppo={"num_envs": 16, "num_steps": 50, "num_minibatches": 4, "hidden_sizes": [64, 64]},
    )
    t = time.perf_counter()
    res = sweep.run(cfg, log=False)
    t_sweep = time.perf_counter() - t
    env, params, _ = sweep.build(cfg)
    pcfg = cfg.ppo_config()
    key = jax.random.PRNGKey(0)
    # separate runs, each with its own compile (what 16 separate processes would pay)
    measured = 2 if quick else 4
    t = time.perf_counter()
    for i in range(measured):
        one = jax.tree.map(lambda x, i=i: x[i], params)
        fn = jax.jit(
            ppo.make_train(pcfg, env, env.default_params)
        )  # a fresh function: a fresh compile
        jax.block_until_ready(fn(key, one)["metrics"]["episode_return"])
    per_separate = (time.perf_counter() - t) / measured
    # separate runs sharing one compile (params are data): execution only
    fn = jax.jit(ppo.make_train(pcfg, env, env.default_params))
    jax.block_until_ready(
        fn(key, jax.tree.map(lambda x: x[0], params))["metrics"]["episode_return"]
    )
    t = time.perf_counter()
    for i in range(16):
        jax.block_until_ready(
            fn(key, jax.tree.map(lambda x, i=i: x[i], params))["metrics"]["episode_return"]
        )
    t_warm = time.perf_counter() - t
    return {
        "scenarios": 16,
        "sweep_s": t_sweep,
        "sweep_compile_s": res["compile_s"],
        "sweep_run_s": res["run_s"],
        "separate_runs_s": 16 * per_separate,
        "separate_measured": measured,
        "separate_one_compile_s": t_warm,
        "speedup_vs_separate": 16 * per_separate / t_sweep,
        "speedup_vs_one_compile_sequential": t_warm / res["run_s"],
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--core-worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--num-processes", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--process-id", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--updates", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    updates = args.updates = args.updates or (2 if args.quick else 6)
    if args.worker:
        return worker(args)
    if args.core_worker:
        return core_worker(args)

    import jax

    import jaxdt
    from jaxdt import parallel

    devices = jax.devices()
    if len(devices) < 2:
        raise SystemExit("needs 2 host devices: XLA_FLAGS=--xla_force_host_platform_device_count=2")
    one, two = parallel.make_mesh(devices[:1]), parallel.make_mesh(devices[:2])
    res: dict = {
        "machine": {
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "devices": len(devices),
        },
        "versions": {"jax": jax.__version__, "jaxdt": jaxdt.__version__},
        "command": "python benchmarks/scaling.py" + (" --quick" if args.quick else ""),
    }
    n_env, steps = env_size(args.quick)
    # cores busy (CPU time / wall time): one device already keeps most of the 2 cores busy, which
    # bounds what a second device can add: at equal work per core-second, 2 / busy_1 at most.
    (e1, c1), (e2, c2) = time_env(devices[:1], n_env, steps), time_env(devices[:2], n_env, steps)
    res["env"] = {
        "num_envs": n_env,
        "one_device": e1,
        "two_devices": e2,
        "speedup": e2 / e1,
        "cores_busy": {"one_device": c1, "two_devices": c2},
    }
    print(
        f"env stepping ({n_env} envs): {e1:,.0f} -> {e2:,.0f} steps/s on 2 devices ({e2 / e1:.2f}x);"
        f" cores busy {c1:.2f} -> {c2:.2f}",
        flush=True,
    )
    (t1, b1), (t2, b2) = (
        time_training(one, args.quick, updates),
        time_training(two, args.quick, updates),
    )
    cfg = train_config(args.quick)
    res["train_devices"] = {
        "num_envs": cfg.num_envs,
        "one_device": t1,
        "two_devices": t2,
        "speedup": t2 / t1,
        "cores_busy": {"one_device": b1, "two_devices": b2},
    }
    print(
        f"PPO training ({cfg.num_envs} envs): {t1:,.0f} -> {t2:,.0f} steps/s on 2 devices ({t2 / t1:.2f}x);"
        f" cores busy {b1:.2f} -> {b2:.2f}",
        flush=True,
    )
    p2 = two_processes(args.quick, updates)
    res["train_processes"] = {"one_process": t1, "two_processes": p2, "speedup": p2 / t1}
    print(
        f"PPO training, 2 processes x 1 device (gloo): {p2:,.0f} steps/s ({p2 / t1:.2f}x one process)",
        flush=True,
    )
    res["per_core"] = pc = per_core(args.quick, updates)
    if "skipped" not in pc:
        print(
            f"one device per core (taskset), 1 -> 2: env stepping {pc['env']['one_core_one_device']:,.0f} -> "
            f"{pc['env']['two_cores_two_devices']:,.0f} ({pc['env']['speedup']:.2f}x); PPO training "
            f"{pc['train']['one_core_one_device']:,.0f} -> {pc['train']['two_cores_two_devices']:,.0f} "
            f"({pc['train']['speedup']:.2f}x)",
            flush=True,
        )
    res["sweep"] = sweep_vs_separate(args.quick)
    s = res["sweep"]
    print(
        f"16-scenario sweep: {s['sweep_s']:.1f} s vs {s['separate_runs_s']:.1f} s as separate runs "
        f"({s['speedup_vs_separate']:.1f}x); vs one-compile sequential runs: execution "
        f"{s['speedup_vs_one_compile_sequential']:.2f}x",
        flush=True,
    )
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = "scaling_quick" if args.quick else "scaling"
    (out / f"{name}.json").write_text(json.dumps(res, indent=2))
    plot(res, out / f"{name}.png")
    print(f"wrote {out / name}.json and .png")
    return res


def plot(res: dict, path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    # first three: 1 and 2 devices (or processes) on the same 2 cores; then one core per device
    labels = ["env\ndevices\n2 cores", "training\ndevices\n2 cores", "training\nprocesses\n2 cores"]
    speedups = [
        res["env"]["speedup"],
        res["train_devices"]["speedup"],
        res["train_processes"]["speedup"],
    ]
    colors = ["tab:blue", "tab:orange", "tab:green"]
    if "skipped" not in res.get("per_core", {"skipped": ""}):
        labels += ["env\ndevices\na core each", "training\ndevices\na core each"]
        speedups += [res["per_core"]["env"]["speedup"], res["per_core"]["train"]["speedup"]]
        colors += ["tab:cyan", "tab:olive"]
    ax[0].bar(labels, speedups, color=colors)
    ax[0].tick_params(axis="x", labelsize=8)
    ax[0].axhline(2.0, color="k", ls="--", lw=1, label="ideal (2x)")
    ax[0].set(ylabel="speed-up, 1 -> 2", title="scaling on a 2-core machine")
    ax[0].legend()
    s = res["sweep"]
    ax[1].bar(
        ["16 separate runs", "16 runs, one compile,\none after another", "one sweep"],
        [s["separate_runs_s"], s["separate_one_compile_s"] + s["sweep_compile_s"], s["sweep_s"]],
        color=["tab:gray", "tab:blue", "tab:red"],
    )
    ax[1].set(ylabel="wall time (s)", title="16-scenario sweep")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
