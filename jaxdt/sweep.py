"""Scenario sweeps in one compile: PPO on a grid of scenarios x seeds, vmapped and sharded.

    cfg = SweepConfig(grid={"jamming_power_dbm": [18, 24, 30], "jam_scheme": ["fixed_jamming", "mode_switching"]},
                      seeds=5, total_timesteps=100_000)
    result = sweep.run(cfg)                       # every run of the grid in ONE jitted program
    result["points"][i], result["secure_throughput"]["mean"][i]

Every scenario's numbers are data in ``EnvParams``, so the grid x seeds becomes one leading batch
axis of ``jax.vmap(train)`` -- a single compile -- and that axis is sharded over the devices of
a ``jaxdt.parallel`` mesh (runs are independent: no collectives at all). The numbers of GUs and
LE-UAVs fix array shapes; a sweep over ``num_gus`` or ``num_uavs`` pads every scenario to the
largest value with ``EnvParams.gu_mask`` / ``uav_mask``: padded GUs generate nothing and send
nothing; padded UAVs never move, collect, relay, receive or jam and count in no penalty; both are
observed as zeros, so they appear nowhere in rewards (tested against unpadded envs), and the
policy's categorical heads are masked so it never chooses them (``actions.action_mask``). Other
shape-fixing fields (the follower kind, ...) cannot be swept in one compile: run one sweep per value.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import jaxdt
from jaxdt import parallel, validation
from jaxdt.envs.secure_uav import STATIC_FIELDS, SecureUAV
from jaxdt.rl import ppo

METRICS = ("secure_throughput", "throughput", "eavesdropped")
PADDED = ("num_gus", "num_uavs")  # shape-fixing fields a sweep handles by padding with masks


@dataclass(frozen=True)
class SweepConfig:
    """A grid of ScenarioConfig values (cartesian product) x ``seeds``, each trained by PPO in
    the real env for ``total_timesteps``. ``final_fraction``: the last part of training whose
    per-update means are reported."""

    grid: dict
    scenario: dict = field(default_factory=dict)
    seeds: int = 3
    total_timesteps: int = 100_000
    ppo: dict = field(default_factory=dict)
    final_fraction: float = 0.2
    seed: int = 0
    # > 0: after training, every run's final policy is also deployed for this many slots in its
    # scenario (sampled actions, auto-reset), all runs in one vmapped program -> result["deployed"]
    deploy_slots: int = 0

    def __post_init__(self):
        def check(name, ok, expected):
            validation.check("SweepConfig", name, getattr(self, name), ok, expected)

        check(
            "grid",
            isinstance(self.grid, dict) and len(self.grid) > 0,
            "a non-empty dict field -> list of values",
        )
        fields_ = {f.name for f in dataclasses.fields(jaxdt.ScenarioConfig)}
        for name, values in self.grid.items():
            if name not in fields_:
                raise ValueError(
                    f"SweepConfig.grid: {name!r} is not a ScenarioConfig field; valid: {sorted(fields_)}"
                )
            if name in STATIC_FIELDS and name not in PADDED:
                raise ValueError(
                    f"SweepConfig.grid: {name!r} fixes array shapes or code paths and cannot be swept in one "
                    f"compile (sweepable by padding: {list(PADDED)}); run one sweep per value instead"
                )
            if not isinstance(values, (list, tuple)) or len(values) == 0:
                raise ValueError(
                    f"SweepConfig.grid[{name!r}]={values!r} must be a non-empty list of values"
                )
        check("seeds", isinstance(self.seeds, int) and self.seeds >= 1, "an integer >= 1")
        check(
            "total_timesteps",
            isinstance(self.total_timesteps, int) and self.total_timesteps >= 1,
            "an integer >= 1",
        )
        check("final_fraction", 0.0 < self.final_fraction <= 1.0, "in (0, 1]")
        check(
            "deploy_slots",
            isinstance(self.deploy_slots, int) and self.deploy_slots >= 0,
            "an integer >= 0",
        )
        check("ppo", isinstance(self.ppo, dict), "a dict of PPOConfig overrides")
        check("scenario", isinstance(self.scenario, dict), "a dict of ScenarioConfig overrides")
        for point in self.points():  # every scenario of the grid is validated now
            self.base().replace(**point)

    def base(self) -> jaxdt.ScenarioConfig:
        return jaxdt.ScenarioConfig().replace(**self.scenario)

    def points(self) -> list[dict]:
        names = list(self.grid)
        return [
            dict(zip(names, combo)) for combo in itertools.product(*(self.grid[n] for n in names))
        ]

    def ppo_config(self) -> ppo.PPOConfig:
        base = dict(
            num_envs=16,
            num_steps=50,
            num_minibatches=4,
            gamma=0.95,
            actor_lr=3e-4,
            critic_lr=1e-3,
            ent_coef=0.003,
            reward_scale=0.2,
            hidden_sizes=(64, 64),
            anneal_lr=False,
        )
        cfg = {**base, **{k: tuple(v) if isinstance(v, list) else v for k, v in self.ppo.items()}}
        batch = cfg["num_envs"] * cfg["num_steps"]
        return ppo.PPOConfig(
            total_timesteps=max(batch, self.total_timesteps // batch * batch),
            log_info_keys=METRICS,
            **cfg,
        )


def padded_params(env: SecureUAV, scenario: jaxdt.ScenarioConfig):
    """Params of ``scenario`` in ``env``'s (larger or equal) GU and UAV capacity: the first
    ``scenario.num_gus`` GUs and ``scenario.num_uavs`` UAVs are real (the same world and draws as
    an unpadded env of that size: every draw is prefix-consistent), the rest masked out."""
    for name in PADDED:
        if getattr(scenario, name) > getattr(env.cfg, name):
            raise ValueError(
                f"{name}={getattr(scenario, name)} exceeds the sweep's capacity {getattr(env.cfg, name)}"
            )
    params = env.make_params(scenario.replace(num_gus=env.cfg.num_gus, num_uavs=env.cfg.num_uavs))
    mask = lambda n, cap: (jnp.arange(cap) < n).astype(jnp.float32)  # noqa: E731
    return params.replace(
        gu_mask=mask(scenario.num_gus, env.cfg.num_gus),
        uav_mask=mask(scenario.num_uavs, env.cfg.num_uavs),
    )


def build(cfg: SweepConfig):
    """-> (env at the grid's capacity, stacked params [S, ...], scenario points [S])."""
    base = cfg.base()
    points = cfg.points()
    capacity = {name: max(getattr(base.replace(**p), name) for p in points) for name in PADDED}
    env = SecureUAV(base.replace(**capacity))
    stacked = [padded_params(env, base.replace(**p)) for p in points]
    params = jax.tree.map(lambda *xs: jnp.stack(xs), *stacked)
    return env, params, points


def make_train(cfg: SweepConfig, env: SecureUAV):
    """``train(key, params)`` of one run of the sweep (padding masked out of the policy)."""
    return ppo.make_train(cfg.ppo_config(), env, env.default_params, action_mask_fn=env.action_mask)


def make_deploy(cfg: SweepConfig, env: SecureUAV):
    """``deploy(key, actor_params, params) -> {metric: mean over cfg.deploy_slots slots}``: one
    run's final policy acting (sampled, under the same action mask as in training) in its scenario."""
    act = ppo.make_policy_act(cfg.ppo_config(), env, env.default_params)

    def deploy(key, actor_params, params):
        def slot(carry, k):
            obs, state = carry
            k_act, k_env = jax.random.split(k)
            action = act(actor_params, obs, k_act, env.action_mask(state, params))
            obs, state, _, _, _, info = env.step(k_env, state, action, params)
            return (obs, state), {m: info[m] for m in METRICS}

        k_reset, k_run = jax.random.split(key)
        traces = jax.lax.scan(
            slot, env.reset(k_reset, params), jax.random.split(k_run, cfg.deploy_slots)
        )[1]
        return jax.tree.map(jnp.mean, traces)

    return deploy


def _stats(values: np.ndarray) -> dict:
    """values [S, seeds] -> mean and 95% CI over seeds per scenario, and the raw values."""
    from jaxdt.stats import mean_ci

    mean, half = mean_ci(values, axis=1)
    return {"mean": mean.tolist(), "ci95": half.tolist(), "per_seed": values.tolist()}


def run(cfg: SweepConfig, mesh=None, log: bool = True) -> dict[str, Any]:
    """Train every (scenario, seed) of the grid in one compiled program. -> results dict.

    mesh: a ``jaxdt.parallel`` mesh; the run axis (scenarios x seeds, padded to a multiple of
    the device count with repeats that are then dropped) is sharded over it.
    """
    env, params, points = build(cfg)
    pcfg = cfg.ppo_config()
    s, n = len(points), cfg.seeds
    runs = s * n
    width = runs if mesh is None else math.ceil(runs / mesh.size) * mesh.size
    run_idx = np.minimum(np.arange(width), runs - 1)  # padding repeats the last run
    scen_idx, seed_idx = run_idx // n, run_idx % n
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(cfg.seed), i))(
        jnp.asarray(seed_idx)
    )
    batch_params = jax.tree.map(lambda x: x[scen_idx], params)
    if mesh is not None:
        keys, batch_params = jax.device_put((keys, batch_params), parallel.batch_sharding(mesh))
    train = jax.jit(jax.vmap(make_train(cfg, env), in_axes=(0, 0)))
    if log:
        where = "1 device" if mesh is None else f"{mesh.size} devices"
        print(
            f"[sweep] {s} scenarios x {n} seeds = {runs} runs of {pcfg.num_updates * pcfg.batch_size} "
            f"steps in one program on {where}",
            flush=True,
        )
    t0 = time.perf_counter()
    compiled = train.lower(keys, batch_params).compile()
    t1 = time.perf_counter()
    out = compiled(keys, batch_params)
    metrics = parallel.to_host(out["metrics"])
    t2 = time.perf_counter()
    tail = max(1, int(round(cfg.final_fraction * pcfg.num_updates)))
    result: dict[str, Any] = {
        "points": points,
        "grid": cfg.grid,
        "seeds": n,
        "compile_s": t1 - t0,
        "run_s": t2 - t1,
        "env_steps": runs * pcfg.num_updates * pcfg.batch_size,
    }
    for m in METRICS + ("episode_return",):
        final = np.asarray(metrics[m])[:runs, -tail:].mean(axis=1).reshape(s, n)  # [S, seeds]
        if not np.all(np.isfinite(final)):
            raise FloatingPointError(f"sweep metric {m} is not finite for some runs: {final}")
        result[m] = _stats(final)
    result["curves"] = {
        m: np.asarray(metrics[m])[:runs].reshape(s, n, -1).mean(axis=1).tolist() for m in METRICS
    }
    if cfg.deploy_slots:
        keys_dep = jax.vmap(lambda k: jax.random.fold_in(k, 1))(keys)  # not a key the training used
        actors = out["train_state"].params["actor"]
        deployed = parallel.to_host(
            jax.jit(jax.vmap(make_deploy(cfg, env)))(keys_dep, actors, batch_params)
        )
        result["deployed"] = {
            m: _stats(np.asarray(deployed[m])[:runs].reshape(s, n)) for m in METRICS
        }
        result["deployed"]["slots"] = cfg.deploy_slots
    if log:
        for i, p in enumerate(points):
            print(
                f"[sweep] {p}: secure throughput {result['secure_throughput']['mean'][i]:.3f} "
                f"± {result['secure_throughput']['ci95'][i]:.3f}",
                flush=True,
            )
        print(
            f"[sweep] compile {t1 - t0:.1f} s, run {t2 - t1:.1f} s "
            f"({result['env_steps'] / (t2 - t1):,.0f} env steps/s incl. updates)",
            flush=True,
        )
    return result


__all__ = ["SweepConfig", "build", "make_deploy", "make_train", "padded_params", "run"]
