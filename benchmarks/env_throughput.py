"""Environment stepping throughput: jitted lax.scan rollouts vs a NumPy env stepped one at a time.

    python benchmarks/env_throughput.py            # full run (a few minutes on 2 cores)
    python benchmarks/env_throughput.py --quick    # CI-sized smoke run

Measures, in one run on the same machine:
  * steps/s of ``jit(scan(vmap(env.step)))`` with random valid actions at paper scale, for batches
    1 .. 16384, on 1 XLA CPU device and with the batch sharded over 2 host devices;
  * the NumPy reference (``tests/reference/numpy_fast.py``: the same step, vectorised over GUs and
    UAVs, one env at a time, the way a Gymnasium env is stepped) -> the speed-up ratio;
  * steps/s for each follower kind, and the cost vs number of GUs (10-200) and UAVs (1-10).
Writes ``benchmarks/results/env_throughput.json`` and ``.png``.
"""

from __future__ import annotations

import os

# XLA's CPU backend runs one fused loop per device on one core: 2 host devices use both cores.
os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")

import argparse  # noqa: E402
import json  # noqa: E402
import pathlib  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import Mesh, NamedSharding, PartitionSpec  # noqa: E402

import jaxdt  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"


def make_rollout(env, params, num_envs: int, num_steps: int):
    space = env.action_space(params)

    def rollout(keys):
        """keys: [num_envs] -> total reward (forces the whole rollout to run)."""
        obs, state = jax.vmap(env.reset, (0, None))(keys, params)

        def body(carry, _):
            state, keys = carry
            split = jax.vmap(lambda k: jax.random.split(k, 3))(keys)
            action = jax.vmap(space.sample)(split[:, 1])
            obs, state, reward, *_ = jax.vmap(env.step, (0, 0, 0, None))(
                split[:, 2], state, action, params
            )
            return (state, split[:, 0]), reward

        _, rewards = jax.lax.scan(body, (state, keys), None, length=num_steps)
        return rewards.sum()

    return jax.jit(rollout)


def time_jax(
    env, params, num_envs: int, num_steps: int, devices, repeats: int = 3, min_time_s: float = 0.0
) -> float:
    """Env steps/s of the best of >= ``repeats`` calls (and >= ``min_time_s`` of calls), compile
    excluded, batch sharded over ``devices``."""
    return time_jax_and_cores(env, params, num_envs, num_steps, devices, repeats, min_time_s)[0]


def best_of(call, repeats: int, min_time_s: float = 0.0) -> tuple[float, float]:
    """Time ``call()`` (which blocks until its result is ready) at least ``repeats`` times and for
    at least ``min_time_s`` in all (at most 100 calls). -> (best wall time in s, cores busy: the
    process's CPU time over the wall time of the timed calls, all threads counted; 2.0 means both
    cores of this machine were busy)."""
    best, spent, calls = np.inf, 0.0, 0
    cpu = time.process_time()
    while calls < repeats or (spent < min_time_s and calls < 100):
        t = time.perf_counter()
        call()
        elapsed = time.perf_counter() - t
        best, spent, calls = min(best, elapsed), spent + elapsed, calls + 1
    return best, (time.process_time() - cpu) / spent


def time_jax_and_cores(
    env, params, num_envs: int, num_steps: int, devices, repeats: int = 3, min_time_s: float = 0.0
) -> tuple[float, float]:
    """(``time_jax``'s steps/s, cores busy as in ``best_of``)."""
    mesh = Mesh(np.array(devices), ("batch",))
    shardable = num_envs % len(devices) == 0
    keys = jax.random.split(jax.random.PRNGKey(0), num_envs)
    keys = jax.device_put(
        keys, NamedSharding(mesh, PartitionSpec("batch")) if shardable else devices[0]
    )
    fn = make_rollout(env, params, num_envs, num_steps)
    fn(keys).block_until_ready()  # compile
    best, cores = best_of(lambda: fn(keys).block_until_ready(), repeats, min_time_s)
    return num_envs * num_steps / best, cores


def time_numpy(cfg, num_steps: int) -> float | None:
    """steps/s of the vectorised NumPy step, one env at a time."""
    sys.path.insert(0, str(ROOT))
    try:
        from tests.reference import numpy_fast
    except ImportError:
        return None
    env = numpy_fast.NumpyEnv(cfg, seed=0)
    env.reset()
    rng = np.random.default_rng(0)
    env.step(env.sample_action(rng))
    t = time.perf_counter()
    for _ in range(num_steps):
        env.step(env.sample_action(rng))
    return num_steps / (time.perf_counter() - t)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes (CI smoke run)")
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    devices = jax.devices()
    one, all_devs = devices[:1], devices
    steps = 20 if args.quick else 100
    batches = [1, 64, 1024] if args.quick else [1, 64, 256, 1024, 4096, 16384]
    env, params = jaxdt.make("SecureUAV-v0")
    res: dict = {
        "machine": {
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "devices": len(devices),
        },
        "versions": {"jax": jax.__version__, "jaxdt": jaxdt.__version__},
        "command": "python benchmarks/env_throughput.py" + (" --quick" if args.quick else ""),
        "steps_per_rollout": steps,
    }

    print(f"devices: {devices}")
    # cores busy = process CPU time / wall time (both cores busy = 2.0): one device already keeps
    # most of them busy at large batches, which bounds what sharding over a second can add.
    res["batch"] = {
        "sizes": batches,
        "one_device": [],
        "sharded": [],
        "cores_busy_one_device": [],
        "cores_busy_sharded": [],
    }
    for b in batches:
        s1, c1 = time_jax_and_cores(env, params, b, steps, one)
        shard = len(all_devs) > 1 and b >= len(all_devs)
        s2, c2 = time_jax_and_cores(env, params, b, steps, all_devs) if shard else (s1, c1)
        res["batch"]["one_device"].append(s1)
        res["batch"]["sharded"].append(s2)
        res["batch"]["cores_busy_one_device"].append(c1)
        res["batch"]["cores_busy_sharded"].append(c2)
        print(
            f"batch {b:6d}: {s1:12,.0f} steps/s on 1 device, {s2:12,.0f} on {len(all_devs)} devices"
            f" (cores busy {c1:.2f} / {c2:.2f})"
        )
    best = max(res["batch"]["sharded"] + res["batch"]["one_device"])
    res["best_steps_per_s"] = best
    res["sharding_speedup_at_largest_batch"] = (
        res["batch"]["sharded"][-1] / res["batch"]["one_device"][-1]
    )

    np_rate = time_numpy(env.cfg, 200 if args.quick else 1000)
    res["numpy_steps_per_s"] = np_rate
    res["speedup_vs_numpy"] = best / np_rate if np_rate else None
    if np_rate:
        print(f"numpy reference: {np_rate:,.0f} steps/s -> jaxdt is {best / np_rate:,.1f}x faster")

    big = 1024  # follower / GU / UAV sweeps at a batch where throughput has saturated (see the batch sweep)
    res["sweep_batch"] = big
    res["followers"] = {}
    for kind in ("best_response", "static", "patrol", "follow_nearest"):
        e, p = jaxdt.make("SecureUAV-v0", follower=kind)
        res["followers"][kind] = time_jax(e, p, big, steps, all_devs)
        print(f"follower {kind:15s}: {res['followers'][kind]:12,.0f} steps/s (batch {big})")

    res["num_gus"] = {
        "values": [10, 50, 100, 200] if not args.quick else [10, 50],
        "steps_per_s": [],
    }
    for q in res["num_gus"]["values"]:
        e, p = jaxdt.make("SecureUAV-v0", num_gus=q)
        res["num_gus"]["steps_per_s"].append(time_jax(e, p, big, steps, all_devs))
        print(f"num_gus {q:4d}: {res['num_gus']['steps_per_s'][-1]:12,.0f} steps/s")
    res["num_uavs"] = {"values": [1, 3, 5, 10] if not args.quick else [1, 3], "steps_per_s": []}
    for z in res["num_uavs"]["values"]:
        e, p = jaxdt.make("SecureUAV-v0", num_uavs=z)
        res["num_uavs"]["steps_per_s"].append(time_jax(e, p, big, steps, all_devs))
        print(f"num_uavs {z:3d}: {res['num_uavs']['steps_per_s'][-1]:12,.0f} steps/s")

    name = "env_throughput_quick" if args.quick else "env_throughput"
    (out / f"{name}.json").write_text(json.dumps(res, indent=2))
    plot(res, out / f"{name}.png")
    print(f"wrote {out / name}.json and .png")
    return res


def plot(res: dict, path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    b = res["batch"]
    ax[0].loglog(b["sizes"], b["one_device"], "o-", label="jaxdt, 1 device")
    ax[0].loglog(
        b["sizes"], b["sharded"], "s-", label=f"jaxdt, {res['machine']['devices']} devices"
    )
    if res.get("numpy_steps_per_s"):
        ax[0].axhline(
            res["numpy_steps_per_s"], color="k", ls="--", label="NumPy, one env at a time"
        )
    ax[0].set(xlabel="parallel envs", ylabel="env steps / s", title="SecureUAV-v0 throughput")
    ax[0].legend()
    ax[1].plot(res["num_gus"]["values"], res["num_gus"]["steps_per_s"], "o-")
    ax[1].set(
        xlabel="number of GUs",
        ylabel="env steps / s",
        title=f"cost vs GUs (3 UAVs, {res['sweep_batch']} envs)",
    )
    ax[2].plot(res["num_uavs"]["values"], res["num_uavs"]["steps_per_s"], "o-")
    ax[2].set(xlabel="number of LE-UAVs", ylabel="env steps / s", title="cost vs UAVs (30 GUs)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
