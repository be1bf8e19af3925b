"""Twin vs real environment stepping at the same batch (issue target: twin >= 0.5 x real).

    python benchmarks/twin_step.py [--quick]

Builds a twin from one short DT-SLAM round (real samples -> GPR channel map, EA-motion GPR,
demand posterior), then times jit(scan(vmap(step))) rollouts of random actions in the real env and
in the twin, same batch and length, compile excluded. Writes benchmarks/results/twin_step.json.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import time

import jax

import jaxdt
from jaxdt import slam
from jaxdt.envs.twin import TwinUAV

OUT = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "results"


def steps_per_s(env, params, n: int, steps: int) -> float:
    space = env.action_space(params)

    @jax.jit
    def roll(key):
        keys = jax.random.split(key, n)
        _, st = jax.vmap(env.reset, (0, None))(keys, params)

        def body(st, k):
            ka, ks = jax.random.split(k)
            a = jax.vmap(space.sample)(jax.random.split(ka, n))
            _, st, r, *_ = jax.vmap(env.step, (0, 0, 0, None))(
                jax.random.split(ks, n), st, a, params
            )
            return st, r.sum()

        return jax.lax.scan(body, st, jax.random.split(key, steps))[1].sum()

    roll(jax.random.PRNGKey(0)).block_until_ready()
    best = float("inf")
    for r in range(3):
        t = time.perf_counter()
        roll(jax.random.PRNGKey(r + 1)).block_until_ready()
        best = min(best, time.perf_counter() - t)
    return n * steps / best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    h = slam.run(
        slam.SlamConfig(
            rounds=1,
            deploy_slots=60,
            twin_timesteps=3200,
            gp_steps=10,
            log=False,
            ppo={"num_envs": 32, "num_steps": 50, "num_minibatches": 4},
        )
    )[0]
    env, params = jaxdt.make("SecureUAV-v0")
    twin_env = TwinUAV(env.cfg)
    twin_params = twin_env.make_params(env.cfg, h.twin)
    res = {
        "command": "python benchmarks/twin_step.py" + (" --quick" if args.quick else ""),
        "load_avg_1min": os.getloadavg()[0],
        "rows": [],
    }
    for n in [256] if args.quick else [256, 1024, 4096]:
        real = steps_per_s(env, params, n, 50)
        twin = steps_per_s(twin_env, twin_params, n, 50)
        res["rows"].append(
            {
                "num_envs": n,
                "real_steps_per_s": real,
                "twin_steps_per_s": twin,
                "ratio": twin / real,
            }
        )
        print(
            f"batch {n:5d}: real {real:12,.0f}  twin {twin:12,.0f} steps/s  twin/real {twin / real:5.2f}"
        )
    OUT.mkdir(parents=True, exist_ok=True)
    name = "twin_step_quick.json" if args.quick else "twin_step.json"
    (OUT / name).write_text(json.dumps(res, indent=2))
    print(f"wrote {OUT / name}")


if __name__ == "__main__":
    main()
