"""Scenario sweeps in one compile: PPO on a grid of scenarios x seeds, vmapped and sharded.

    cfg = SweepConfig(grid={"jamming_power_dbm": [18, 24, 30], "jam_scheme": ["fixed_jamming", "mode_switching"]},
                      seeds=5, total_timesteps=100_000)
    result = sweep.run(cfg, cache_dir="runs/.cache/sweep")  # every run of the grid, ONE compile
    result["points"][i], result["secure_throughput"]["mean"][i]

Every scenario's numbers are data in ``EnvParams``, so the grid x seeds becomes one leading batch
axis of ``jax.vmap(train)`` -- a single compile -- and that axis is sharded over the devices of
a ``jaxdt.parallel`` mesh (runs are independent: no collectives at all). The runs are trained in
chunks of ``SweepConfig.chunk_runs`` (default: ``seeds``) by that one compiled program; with
``cache_dir`` every finished chunk is kept on disk, so a killed sweep rerun with the same config
trains only the chunks it had not finished.

The numbers of GUs and LE-UAVs fix array shapes; a sweep over ``num_gus`` or ``num_uavs`` pads
every scenario to the largest value with ``EnvParams.gu_mask`` / ``uav_mask``: padded GUs
generate nothing and send nothing; padded UAVs never move, collect, relay, receive or jam and count in no penalty; both are
observed as zeros, so they appear nowhere in rewards (tested against unpadded envs), and the
policy's categorical heads are masked so it never chooses them (``actions.action_mask``). Other
shape-fixing fields (the follower kind, ...) cannot be swept in one compile: run one sweep per value.
"""

from __future__ import annotations

import dataclasses
import io
import itertools
import math
import pathlib
import time
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import jaxdt
from jaxdt import parallel, provenance, validation
from jaxdt import runs as runs_io
from jaxdt.envs.secure_uav import STATIC_FIELDS, SecureUAV
from jaxdt.rl import ppo

METRICS = ("secure_throughput", "throughput", "eavesdropped")
PADDED = ("num_gus", "num_uavs")  # shape-fixing fields a sweep handles by padding with masks

provenance.model_fingerprint()  # fixed at import, alongside the model code this process runs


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
    # runs (scenario x seed) trained by one program at a time, the chunks of a killed sweep that
    # ``run(cache_dir=)`` keeps; 0: ``seeds``. Rounded up to a multiple of the device count.
    chunk_runs: int = 0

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
        check(
            "chunk_runs",
            isinstance(self.chunk_runs, int)
            and not isinstance(self.chunk_runs, bool)
            and self.chunk_runs >= 0,
            "an integer >= 0 (0: seeds)",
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

    def chunk_width(self, devices: int = 1) -> int:
        """Runs per chunk on ``devices`` devices: ``chunk_runs`` (0: ``seeds``) rounded up to a
        multiple of ``devices``, and no more than every run of the grid (so rounded)."""
        per = lambda k: math.ceil(k / devices) * devices  # noqa: E731
        return min(per(self.chunk_runs or self.seeds), per(len(self.points()) * self.seeds))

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


def _cache_folder(cfg: SweepConfig, cache_dir, width: int, devices: int) -> pathlib.Path:
    """``cache_dir/sweep-<hash>``: the hash of everything that decides a chunk's numbers (the
    whole config, the chunk width and device count that shape the program, the backend, the
    library versions and the model code's fingerprint)."""
    what = (
        f"{sorted(provenance.versions().items())}|{jax.default_backend()}|{cfg!r}|"
        f"devices={devices}|chunk_width={width}"
    )
    folder = pathlib.Path(cache_dir) / f"sweep-{provenance.cache_key(what)}"
    folder.mkdir(parents=True, exist_ok=True)
    if not (folder / "config.txt").is_file():  # for a person browsing the cache
        runs_io.write_text_atomic(folder / "config.txt", what + "\n")
    return folder


def _chunk_path(folder: pathlib.Path, c: int) -> pathlib.Path:
    return folder / f"chunk-{c:05d}.npz"


def _save_chunk(path: pathlib.Path, out: dict[str, np.ndarray]) -> None:
    buf = io.BytesIO()
    np.savez(buf, **out)
    runs_io.write_bytes_atomic(path, buf.getvalue())  # a killed writer leaves no chunk file


def _load_chunk(path: pathlib.Path, expect: dict[str, tuple], run_ids: np.ndarray, log: bool):
    """The chunk's arrays, or None when the file is missing or not a whole chunk of this sweep
    (unreadable, other arrays or shapes): such a chunk is trained again."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {k: np.asarray(z[k]) for k in z.files}
        ok = set(out) == set(expect) | {"runs"} and np.array_equal(out["runs"], run_ids)
        ok = ok and all(out[k].shape == shape for k, shape in expect.items())
    except Exception as e:  # a damaged file of any kind is recomputed, never trusted
        ok, why = False, f"{type(e).__name__}: {e}"
    else:
        why = "not a chunk of this sweep"
    if not ok:
        if log:
            print(f"[sweep] {path} is unusable ({why}): training it again", flush=True)
        return None
    return out


def run(cfg: SweepConfig, mesh=None, log: bool = True, cache_dir=None) -> dict[str, Any]:
    """Train every (scenario, seed) of the grid, in chunks of one compiled program. -> results.

    The runs (scenarios x seeds, flattened scenario-major) are trained ``cfg.chunk_width``
    at a time, every chunk by the same program (compiled once; the last chunk is padded with
    repeats of the last run, dropped afterwards). A run's key is
    ``fold_in(PRNGKey(cfg.seed), seed index)`` whatever the chunking, so the chunk width changes
    a run's numbers by float rounding only (which a long training, being chaotic, can amplify).

    mesh: a ``jaxdt.parallel`` mesh; each chunk's runs are sharded over it.
    cache_dir: each finished chunk is written to ``cache_dir/sweep-<hash>/chunk-NNNNN.npz``
    (atomically), and a rerun of the same sweep loads the chunks found there and trains only
    the others: a killed sweep loses at most the chunk in flight. Single-process runs only.
    """
    env, params, points = build(cfg)
    pcfg = cfg.ppo_config()
    s, n = len(points), cfg.seeds
    runs = s * n
    devices = 1 if mesh is None else mesh.size
    width = cfg.chunk_width(devices)
    n_chunks = math.ceil(runs / width)
    names = METRICS + ("episode_return",)

    def chunk_runs(c: int) -> np.ndarray:  # the chunk's real runs (no padding)
        return np.arange(c * width, min((c + 1) * width, runs))

    def chunk_inputs(c: int):
        run_idx = np.minimum(c * width + np.arange(width), runs - 1)  # padding repeats the last
        scen_idx, seed_idx = run_idx // n, run_idx % n
        keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(cfg.seed), i))(
            jnp.asarray(seed_idx)
        )
        batch_params = jax.tree.map(lambda x: x[scen_idx], params)
        if mesh is not None:
            keys, batch_params = jax.device_put((keys, batch_params), parallel.batch_sharding(mesh))
        return keys, batch_params

    def expect(c: int) -> dict[str, tuple]:
        k = len(chunk_runs(c))
        shapes = {f"metric_{m}": (k, pcfg.num_updates) for m in names}
        if cfg.deploy_slots:
            shapes |= {f"deployed_{m}": (k,) for m in METRICS}
        return shapes

    folder = None if cache_dir is None else _cache_folder(cfg, cache_dir, width, devices)
    chunks: list[dict | None] = [None] * n_chunks
    if folder is not None:
        for c in range(n_chunks):
            chunks[c] = _load_chunk(_chunk_path(folder, c), expect(c), chunk_runs(c), log)
    todo = [c for c in range(n_chunks) if chunks[c] is None]

    train_one = make_train(cfg, env)
    traces = []

    def traced(key, run_params):  # the program every chunk runs: traced and compiled once
        traces.append(1)
        if len(traces) > 1:
            raise AssertionError("sweep: the chunk program was traced twice (a second compile)")
        return train_one(key, run_params)

    train = jax.jit(jax.vmap(traced, in_axes=(0, 0)))
    deploy = jax.jit(jax.vmap(make_deploy(cfg, env))) if cfg.deploy_slots else None
    if log:
        where = "1 device" if mesh is None else f"{mesh.size} devices"
        print(
            f"[sweep] {s} scenarios x {n} seeds = {runs} runs of {pcfg.num_updates * pcfg.batch_size} "
            f"steps, {n_chunks} chunks of {width} runs, one program on {where}",
            flush=True,
        )
        if folder is not None:
            print(
                f"[sweep] {n_chunks - len(todo)}/{n_chunks} chunks cached under {folder}",
                flush=True,
            )
    compile_s = run_s = 0.0
    if todo:
        t0 = time.perf_counter()
        compiled = train.lower(*chunk_inputs(todo[0])).compile()
        compile_s = time.perf_counter() - t0
    for c in todo:
        keys, batch_params = chunk_inputs(c)
        t1 = time.perf_counter()
        out = compiled(keys, batch_params)
        valid = len(chunk_runs(c))
        metrics = parallel.to_host({m: out["metrics"][m] for m in names})
        dt = time.perf_counter() - t1
        run_s += dt
        done = {"runs": chunk_runs(c)}
        done |= {f"metric_{m}": np.asarray(metrics[m])[:valid] for m in names}
        if deploy is not None:
            # a key training never used
            keys_dep = jax.vmap(lambda k: jax.random.fold_in(k, 1))(keys)
            deployed = parallel.to_host(
                deploy(keys_dep, out["train_state"].params["actor"], batch_params)
            )
            done |= {f"deployed_{m}": np.asarray(deployed[m])[:valid] for m in METRICS}
        if folder is not None:
            _save_chunk(_chunk_path(folder, c), done)
        chunks[c] = done
        if log:
            print(f"[sweep] chunk {c + 1}/{n_chunks} trained in {dt:.1f} s", flush=True)
    metrics = {m: np.concatenate([ch[f"metric_{m}"] for ch in chunks]) for m in names}
    tail = max(1, int(round(cfg.final_fraction * pcfg.num_updates)))
    result: dict[str, Any] = {
        "points": points,
        "grid": cfg.grid,
        "seeds": n,
        "compile_s": compile_s,
        "run_s": run_s,
        "env_steps": runs * pcfg.num_updates * pcfg.batch_size,
        "chunks": {"runs": width, "count": n_chunks, "cached": n_chunks - len(todo)},
    }
    for m in names:
        final = metrics[m][:, -tail:].mean(axis=1).reshape(s, n)  # [S, seeds]
        if not np.all(np.isfinite(final)):
            raise FloatingPointError(f"sweep metric {m} is not finite for some runs: {final}")
        result[m] = _stats(final)
    result["curves"] = {m: metrics[m].reshape(s, n, -1).mean(axis=1).tolist() for m in METRICS}
    if cfg.deploy_slots:
        result["deployed"] = {
            m: _stats(np.concatenate([ch[f"deployed_{m}"] for ch in chunks]).reshape(s, n))
            for m in METRICS
        }
        result["deployed"]["slots"] = cfg.deploy_slots
    if log:
        for i, p in enumerate(points):
            print(
                f"[sweep] {p}: secure throughput {result['secure_throughput']['mean'][i]:.3f} "
                f"± {result['secure_throughput']['ci95'][i]:.3f}",
                flush=True,
            )
        if todo:
            trained = sum(len(chunk_runs(c)) for c in todo) * pcfg.num_updates * pcfg.batch_size
            print(
                f"[sweep] compile {compile_s:.1f} s, run {run_s:.1f} s "
                f"({trained / run_s:,.0f} env steps/s incl. updates)",
                flush=True,
            )
        else:
            print("[sweep] every chunk was cached: nothing trained", flush=True)
    return result


__all__ = ["SweepConfig", "build", "make_deploy", "make_train", "padded_params", "run"]
