"""DT-SLAM (Algorithm 1) over a batch of runs: deploy -> fuse -> refit the twin -> (R)PPO in it.

A batch is S independent runs (seeds, and methods that differ only in data: DT-PPO is DT-RPPO
with kappa = 0) stacked on a leading axis. Each round is three compiled programs over that
axis -- the real-env sampler, the twin fit, the twin's PPO -- reused every round (a new buffer
or twin is new data, not a new compile). Run i of a batch starts exactly as a batch of one with
its seed: the same keys, initial policy and first deployment.

    result = run_batch(SlamConfig(rounds=6), num_seeds=16, methods=("dt-ppo", "dt-rppo"))
    result.history["secure_throughput"]    # [32, 6]: run (method-major, then seed) x round

    # a kappa sweep of DT-RPPO in one batch: kappa is data, one run per (kappa, seed)
    result = run_batch(SlamConfig(rounds=6), 16, ["dt-rppo"], kappas=[0.0, 0.5, 2.0])
    result.kappas                           # [48]: run i's kappa (kappa-major, then seed)
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

import jaxdt
from jaxdt import parallel, runs, validation
from jaxdt.envs.twin import TwinUAV
from jaxdt.rl import ppo
from jaxdt.slam import fit as twin_fit
from jaxdt.slam import sampler
from jaxdt.slam import state as slam_state
from jaxdt.slam.config import DT_METHODS, SlamConfig
from jaxdt.twin import buffer as fusion
from jaxdt.twin import models

# per-run history entries of a round, each [S] (interactions is one number per round)
# a table: one row per line reads better than one item per line
HISTORY_KEYS = (
    "secure_throughput", "throughput", "eavesdropped", "reward", "samples", "channel_error_db",
    "twin_return", "twin_mismatch", "twin_bonus", "twin_entropy",
)  # fmt: skip
PHASES = ("deploy", "fit", "train")


@dataclass
class SlamRun:
    """One run of a batch: its method, seed, JSON-able history (lists, one entry per round or
    per update for Ideal PPO) and final policy / fusion buffer / twin (pytrees, no run axis);
    kappa: the RPPO weight it trained with (0 for DT-PPO)."""

    method: str
    seed: int
    history: dict
    policy: Any
    buffer: Any = None
    twin: Any = None
    variant: dict = field(default_factory=dict)
    kappa: float = 0.0


@dataclass
class SlamResult:
    """S runs: ``history[k]`` [S, R] per run and round (``interactions`` [R], shared);
    ``timings[phase]`` [R] wall seconds of each phase for the whole batch; ``policy``,
    ``buffer``, ``twin``: pytrees with a leading run axis S; ``kappas[i]``: run i's kappa."""

    config: SlamConfig
    methods: list[str]
    seeds: list[int]
    history: dict[str, np.ndarray]
    timings: dict[str, np.ndarray]
    policy: Any
    buffer: Any = None
    twin: Any = None
    wall_s: float = 0.0
    variants: list = field(default_factory=list)  # each run's variant (scenario overrides)
    kappas: list = field(default_factory=list)  # each run's kappa (0 for DT-PPO)

    def __len__(self) -> int:
        return len(self.seeds)

    def __getitem__(self, i: int) -> SlamRun:
        take = lambda tree: None if tree is None else jax.tree.map(lambda a: a[i], tree)  # noqa: E731
        variant = self.variants[i] if self.variants else {}
        kappa = float(self.kappas[i]) if self.kappas else 0.0
        hist = {
            "method": self.methods[i],
            "seed": self.seeds[i],
            "variant": variant,
            "kappa": kappa,
            "interactions": np.asarray(self.history["interactions"]).tolist(),
        }
        for k, v in self.history.items():
            if k != "interactions":
                hist[k] = np.asarray(v[i]).tolist()
        for k, v in self.timings.items():
            hist[f"{k}_s"] = np.asarray(v).tolist()
        return SlamRun(
            self.methods[i],
            self.seeds[i],
            hist,
            take(self.policy),
            take(self.buffer),
            take(self.twin),
            variant,
            kappa,
        )

    def runs(self) -> list[SlamRun]:
        return [self[i] for i in range(len(self))]

    def of(
        self, method: str, variant: dict | None = None, kappa: float | None = None
    ) -> list[SlamRun]:
        """The runs of ``method`` (and of ``variant`` and ``kappa``, if given), in seed order."""
        return [
            self[i]
            for i in range(len(self))
            if self.methods[i] == method
            and (variant is None or self.variants[i] == variant)
            and (kappa is None or self.kappas[i] == kappa)
        ]


def _print(cfg: SlamConfig, msg: str) -> None:
    if cfg.log:
        print(msg, flush=True)


def _stack(trees):
    return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)


def _kappa_list(methods: list[str], kappas: Sequence[float] | None) -> list[float] | None:
    if kappas is None:
        return None
    kappas = list(kappas)
    ok = lambda k: validation.is_number(k) and k >= 0  # noqa: E731
    if not kappas or not all(ok(k) for k in kappas):
        raise ValueError(f"kappas={kappas!r} must be a non-empty list of numbers >= 0")
    if "dt-rppo" not in methods:
        raise ValueError(f"kappas: given for methods={methods}, but only dt-rppo has a kappa")
    return [float(k) for k in kappas]


def _members(
    cfg: SlamConfig,
    num_seeds: int,
    methods: Sequence[str] | None,
    variants: Sequence[dict] | None,
    kappas: Sequence[float] | None = None,
):
    """(method, kappa, variant index, seed) of every run: method-major, then kappa (DT-RPPO
    takes every value of ``kappas``, default ``[cfg.kappa]``; DT-PPO is 0), then variant, then
    seed."""
    methods = [cfg.method] if methods is None else list(methods)
    bad = [m for m in methods if m not in DT_METHODS]
    if bad:
        raise ValueError(
            f"methods={bad}: the DT-SLAM batch takes {list(DT_METHODS)}; Ideal PPO "
            "has a point per update, run it with slam.ideal.run_batch"
        )
    if not isinstance(num_seeds, int) or isinstance(num_seeds, bool) or num_seeds < 1:
        raise ValueError(f"num_seeds={num_seeds!r} must be an integer >= 1")
    nv = 1 if variants is None else len(variants)
    if nv < 1:
        raise ValueError("variants: give at least one scenario override dict (or None)")
    grid = _kappa_list(methods, kappas) or [float(cfg.kappa)]
    per = {"dt-rppo": grid, "dt-ppo": [0.0]}
    return [
        (m, k, v, cfg.seed + s)
        for m in methods
        for k in per[m]
        for v in range(nv)
        for s in range(num_seeds)
    ]


def scenario_configs(
    env,
    cfg: SlamConfig,
    scenarios: Sequence[dict] | None,
    num_seeds: int,
    variant: dict | None = None,
):
    """One ScenarioConfig per seed: ``cfg.scenario``, then ``variant``, then ``scenarios[s]``.
    Fields that are data vary along the batch; fields that fix shapes or code paths cannot."""
    if scenarios is None:
        scenarios = [{}] * num_seeds
    if len(scenarios) != num_seeds:
        raise ValueError(
            f"scenarios: {len(scenarios)} given for num_seeds={num_seeds}; give one per seed"
        )
    base = cfg.scenario_config()
    cfgs = []
    for s in scenarios:
        try:
            cfgs.append(base.replace(**{**(variant or {}), **s}))
            env.make_params(cfgs[-1])  # raises for a static (shape-fixing) field
        except ValueError as e:
            raise ValueError(f"scenarios: {e}") from e
    return cfgs


class _Placement:
    """Where the run axis lives: on the default device (no mesh), or sharded over a mesh
    (``put`` makes global arrays from host values; ``get`` brings them back to the host)."""

    def __init__(self, mesh, size: int):
        self.mesh = mesh if mesh is not None and size > 1 else None
        if self.mesh is not None:
            parallel.check_divisible("the batch (num_seeds x methods)", size, self.mesh)

    def put(self, tree):
        if self.mesh is None:
            return tree
        sharding = parallel.batch_sharding(self.mesh)

        def one(x):
            x = np.asarray(x)
            return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])

        return jax.tree.map(one, tree)

    def get(self, tree):
        return tree if self.mesh is None else jax.tree.map(jnp.asarray, parallel.to_host(tree))


# Compiled programs, shared by every batch with the same static configuration.
_CACHE: dict = {}


def _programs(
    real_env, twin_env, cfg: SlamConfig, pcfg: ppo.PPOConfig, example_twin_params, ppo_mesh
):
    key = (
        real_env,
        twin_env,
        pcfg,
        cfg.deploy_slots,
        cfg.delta_min,
        cfg.window,
        cfg.grid_size,
        cfg.gp_steps,
        cfg.motion_capacity,
        cfg.motion_modes,
        ppo_mesh,
    )
    if key not in _CACHE:
        act = ppo.make_policy_act(pcfg, real_env, real_env.default_params)
        sample = sampler.make_sampler(real_env, act, cfg.deploy_slots, cfg.delta_min, cfg.window)
        area = float(real_env.cfg.area_size)
        fit = twin_fit.make_fit(
            area, cfg.grid_size, cfg.gp_steps, cfg.motion_capacity, cfg.motion_modes
        )
        train = ppo.make_train(pcfg, twin_env, example_twin_params, mesh=ppo_mesh)
        # one run trains unbatched (its envs shard over the mesh, if any): the same program
        # with or without a mesh, so one run on 1 or N devices agrees to float summation order
        single_train = jax.jit(train)
        _CACHE[key] = {
            "sample": jax.jit(jax.vmap(sample)),
            "fit_cold": jax.jit(jax.vmap(lambda b, c, p: fit(b, c, p, None))),
            "fit_warm": jax.jit(jax.vmap(fit)),
            "fit_one_cold": jax.jit(lambda b, c, p: fit(b, c, p, None)),
            "fit_one_warm": jax.jit(fit),
            "error": jax.jit(jax.vmap(twin_fit.channel_error_db)),
            "train": jax.jit(jax.vmap(train)),
            "single_train": single_train,
            "split": jax.jit(jax.vmap(lambda k: jax.random.split(k, 3))),
            # [S, slots] rewards, [S] c_ref -> [S]: one program for every kappa and round
            "scale": jax.jit(twin_fit.reward_bonus_scale),
        }
    return _CACHE[key]


def _comparable(cfg: SlamConfig, batch: dict) -> str:
    """The config and batch layout as canonical JSON, less what a resume may change."""
    d = {k: v for k, v in runs.to_jsonable(cfg).items() if k not in ("rounds", "log")}
    return json.dumps({"config": d, "batch": batch}, sort_keys=True)


def _block(tree):
    return jax.tree.map(lambda x: x.block_until_ready() if isinstance(x, jax.Array) else x, tree)


def run_batch(
    cfg: SlamConfig,
    num_seeds: int = 1,
    methods: Sequence[str] | None = None,
    scenarios: Sequence[dict] | None = None,
    *,
    variants: Sequence[dict] | None = None,
    mesh=None,
    checkpoint_dir=None,
    resume: bool = False,
    progress: bool = False,
    callback: Callable[[int, dict], None] | None = None,
    fit_batching: str | None = None,
    kappas: Sequence[float] | None = None,
) -> SlamResult:
    """Algorithm 1 for ``len(methods) x num_seeds`` runs at once (method-major, then seed
    ``cfg.seed + s``). The runs of one seed share their world, keys and initial policy, so a
    difference between methods at a seed is a paired difference.

    methods: DT methods (default ``[cfg.method]``); they differ only in kappa, which is data.
    kappas: DT-RPPO's kappa values (default ``[cfg.kappa]``), crossed with the seeds and
      variants like methods: DT-RPPO runs once per value and seed, all in the one batch
      (``SlamResult.kappas[i]``); kappa = 0 is DT-PPO's program with a zero bonus, exactly.
    scenarios: one ScenarioConfig override dict per seed (data fields only, e.g. world_seed),
      on top of ``cfg.scenario``; the same for every method and variant.
    variants: scenario override dicts crossed with methods and seeds (data fields only, e.g.
      ``[{"jam_scheme": "mode_switching"}, {"jam_scheme": "no_jamming"}]``): every variant
      runs every seed, so variants are paired like methods. ``SlamResult.variants[i]``.
    mesh: a ``jaxdt.parallel`` mesh. With more than one run, the run axis is sharded over it
      (sampler, fits and PPO); with one run, that run's twin envs and minibatches are. Devices
      of one process, or of all processes after ``jax.distributed``.
    checkpoint_dir: after every round the whole state is saved there atomically (process 0);
      ``resume=True`` continues from the newest complete round exactly.
    callback(round, row): after every round, row = that round's per-run history entries [S].
    fit_batching: how the GP fits of the runs execute: "vmap" (one batched program) or "runs"
      (the one-run program per run, back to back); default "runs" on CPU, "vmap" elsewhere.
    """
    if fit_batching is None:
        fit_batching = "runs" if jax.default_backend() == "cpu" else "vmap"
    if fit_batching not in ("vmap", "runs"):
        raise ValueError(f"fit_batching={fit_batching!r} must be 'vmap' or 'runs'")
    t_start = time.perf_counter()
    members = _members(cfg, num_seeds, methods, variants, kappas)
    size = len(members)
    real_env, _ = jaxdt.make("SecureUAV-v0", **cfg.scenario)
    scen = [scenario_configs(real_env, cfg, scenarios, num_seeds, v) for v in (variants or [None])]
    member_scen = [scen[v][s - cfg.seed] for _, _, v, s in members]
    real_params = _stack([real_env.make_params(c) for c in member_scen])
    twin_env = TwinUAV(real_env.cfg)
    base_twin_params = _stack([twin_env.make_params(c) for c in member_scen])
    run_kappas = jnp.asarray([k for _, k, _, _ in members], jnp.float32)
    pcfg = cfg.twin_learner()
    place = _Placement(mesh, size)
    ppo_mesh = mesh if (mesh is not None and size == 1) else None
    example = twin_env.make_params(member_scen[0], _example_twin(real_env, cfg))
    prog = _programs(real_env, twin_env, cfg, pcfg, example, ppo_mesh)
    batch_desc = {
        "members": [[m, v, s] for m, _, v, s in members],
        "variants": runs.to_jsonable(variants),
        "scenarios": runs.to_jsonable(scenarios),
    }
    if kappas is not None:  # only then: a batch without kappas describes itself as before
        batch_desc["kappas"] = [k for _, k, _, _ in members]

    # a resume reads every leaf from the checkpoint: shapes alone, nothing computed
    state = _initial_state(real_env, cfg, members, real_params, pcfg, abstract=resume)
    history = {k: [] for k in ("interactions",) + HISTORY_KEYS}
    timings = {k: [] for k in PHASES}
    warm, first, twin = None, 0, None
    prior = _stack(
        [models.DemandPosterior.prior(real_env.cfg.num_gus, mean=1.0, strength=1.0)] * size
    )
    if resume:
        if checkpoint_dir is None or not slam_state.has_checkpoint(checkpoint_dir):
            raise FileNotFoundError(f"no DT-SLAM checkpoint to resume in {checkpoint_dir!r}")
        state, meta = slam_state.load(checkpoint_dir, state)
        if meta["config"] != _comparable(cfg, batch_desc):
            raise ValueError(
                f"the checkpoint in {checkpoint_dir} was written by a different configuration "
                "or batch (only rounds and log may change on resume)"
            )
        done = len(meta["history"]["interactions"])
        # an entry the checkpoint's code did not record reads as NaN for its rounds
        history = {
            k: [np.asarray(v) for v in meta["history"].get(k, [np.full(size, np.nan)] * done)]
            for k in history
        }
        timings = {k: list(meta["timings"][k]) for k in timings}
        warm, first = slam_state.warm_from_json(meta["warm"]), meta["round"] + 1
        _print(
            cfg, f"[{cfg.method}] resumed after round {first}/{cfg.rounds} from {checkpoint_dir}"
        )

    def refit(buf, counts, warm):
        """The twins of every run from their buffers and demand counts, warm-started from the
        previous fit's hyperparameters where there is one. -> (twin, warm (host), samples)."""
        with jax.enable_x64(True):
            args = (buf, counts, prior) if warm is None else (buf, counts, prior, warm)
            if fit_batching == "vmap":
                out = prog["fit_cold" if warm is None else "fit_warm"](*place.put(args))
                twin, warm, samples = place.get(_block(out))
            else:
                # "runs": the single-run program once per run, dispatched back to back. On XLA's
                # CPU backend the L-BFGS while loops run many times slower batched (vmap) or
                # inside a scan (lax.map) than as a program of their own (docs/PERFORMANCE.md,
                # "Batched seeds"), so the fit is the one phase that is not one batched program.
                one = prog["fit_one_cold" if warm is None else "fit_one_warm"]
                outs = [one(*jax.tree.map(lambda a, i=i: a[i], args)) for i in range(size)]
                twin, warm, samples = _block(_stack(outs))
            return twin, twin_fit.warm_to_host(warm), samples

    z = real_env.cfg.num_uavs
    bar = tqdm(
        total=cfg.rounds,
        initial=first,
        desc=f"{cfg.method} x{size}",
        unit="round",
        disable=not progress,
    )
    for r in range(first, cfg.rounds):
        keys = prog["split"](state.key)  # [S, 3, 2]
        key, k_dep, k_train = keys[:, 0], keys[:, 1], keys[:, 2]
        # 1. deploy in the real env: reports -> fusion buffer, served GUs -> demand counts
        t0 = time.perf_counter()
        counts = state.counts * cfg.demand_forget  # old demand evidence fades (the hotspots move)
        dep = prog["sample"](
            *place.put(
                (
                    k_dep,
                    state.policy["actor"],
                    real_params,
                    state.env_state,
                    state.buffer,
                    counts,
                    state.t_slot,
                )
            )
        )
        env_state, buf, counts, metrics = place.get(_block(dep))
        t1 = time.perf_counter()
        # 2. intra-DT update: refit the GPRs, the demand posterior
        twin, warm, samples = refit(buf, counts, warm)
        if cfg.bonus_scale == "reward":  # c on r_c's scale: r_ref / c_ref per run [I-22]
            scale = prog["scale"](jnp.asarray(metrics["reward"]), twin.prior_mismatch)
        else:
            scale = jnp.ones((size,), jnp.float32)
        twin = twin.replace(kappa=run_kappas, bonus_scale=scale)
        t2 = time.perf_counter()
        # 3. inter-DT learning: (R)PPO in the twin, warm-started from the deployed policy
        twin_params = base_twin_params.replace(twin=twin)
        if size == 1:
            inputs = jax.tree.map(lambda a: a[0], (k_train, twin_params, state.policy))
            if ppo_mesh is not None:
                inputs = parallel.put_replicated(inputs, ppo_mesh)
            res = prog["single_train"](*inputs)
            res = jax.tree.map(
                lambda a: jnp.asarray(a)[None],
                parallel.to_host({"metrics": res["metrics"], "policy": res["train_state"].params}),
            )
        else:
            res = prog["train"](*place.put((k_train, twin_params, state.policy)))
            res = place.get({"metrics": res["metrics"], "policy": res["train_state"].params})
        res = _block(res)
        t3 = time.perf_counter()
        err = prog["error"](twin, real_params, key)
        state = slam_state.SlamState(
            policy=res["policy"],
            env_state=env_state,
            buffer=buf,
            counts=counts,
            key=key,
            t_slot=state.t_slot + cfg.deploy_slots,
        )
        m = res["metrics"]
        row = {
            "secure_throughput": metrics["secure_throughput"].mean(axis=1),
            "throughput": metrics["throughput"].mean(axis=1),
            "eavesdropped": metrics["eavesdropped"].mean(axis=1),
            "reward": metrics["reward"].mean(axis=1),
            "samples": samples,
            "channel_error_db": err,
            "twin_return": m["episode_return"][:, -1],
            "twin_mismatch": m["mismatch"].mean(axis=1),
            "twin_bonus": m["bonus"].mean(axis=1),
            # the policy's entropy (nats, every head together) after the round's last update
            "twin_entropy": m["entropy"][:, -1],
        }
        row = {k: np.asarray(v) for k, v in row.items()}
        history["interactions"].append(np.asarray((r + 1) * cfg.deploy_slots * z))
        for k in HISTORY_KEYS:
            history[k].append(row[k])
        for k, dt in zip(PHASES, (t1 - t0, t2 - t1, t3 - t2), strict=True):
            timings[k].append(dt)
        st = row["secure_throughput"]
        spread = "" if size == 1 else f" (mean of {size}; {st.min():.3f}..{st.max():.3f})"
        _print(
            cfg,
            f"[{cfg.method}] round {r + 1}/{cfg.rounds}: interactions {(r + 1) * cfg.deploy_slots * z:6d}  "
            f"real secure throughput {st.mean():7.3f} Mbit/slot{spread}  samples {int(row['samples'].mean()):4d}  "
            f"channel err {row['channel_error_db'].mean():5.2f} dB  deploy {t1 - t0:4.1f}s fit {t2 - t1:5.1f}s "
            f"train {t3 - t2:5.1f}s",
        )
        if checkpoint_dir is not None and parallel.is_primary():
            meta = {
                "config": _comparable(cfg, batch_desc),
                "warm": slam_state.warm_to_json(warm),
                "history": {k: [np.asarray(v).tolist() for v in vs] for k, vs in history.items()},
                "timings": timings,
            }
            slam_state.save(checkpoint_dir, r, state, meta)
        bar.set_postfix(secure=f"{st.mean():.2f}", samples=int(row["samples"].mean()))
        bar.update()
        if callback is not None:
            callback(r, row)
    bar.close()
    if twin is None and first > 0:
        # resumed after its last round: the checkpoint keeps the data and the last fit's
        # hyperparameters, not the twin, so the final twin is refitted from them (warm-started at
        # the last fit's optimum; its bonus scale is not kept: 1)
        twin, _, _ = refit(state.buffer, state.counts, warm)
        twin = twin.replace(kappa=run_kappas, bonus_scale=jnp.ones((size,), jnp.float32))
    hist = {"interactions": np.asarray(history["interactions"], np.int64)}
    for k in HISTORY_KEYS:
        hist[k] = np.stack(history[k], axis=1) if history[k] else np.zeros((size, 0))
    return SlamResult(
        config=cfg,
        methods=[m for m, *_ in members],
        seeds=[s for *_, s in members],
        history=hist,
        variants=[(variants or [{}])[v] for _, _, v, _ in members],
        kappas=[k for _, k, _, _ in members],
        timings={k: np.asarray(v) for k, v in timings.items()},
        policy=state.policy,
        buffer=state.buffer,
        twin=twin,
        wall_s=time.perf_counter() - t_start,
    )


def _initial_state(
    real_env, cfg: SlamConfig, members, real_params, pcfg, abstract: bool = False
) -> slam_state.SlamState:
    """Each run's round-0 state from its own seed alone: PRNGKey(seed) -> (key, init, reset).
    ``abstract``: its shapes and dtypes only (``jax.ShapeDtypeStruct`` leaves; nothing runs)."""
    actor, critic, _ = ppo.make_actor_critic(pcfg, real_env, real_env.default_params)
    q, z = real_env.cfg.num_gus, real_env.cfg.num_uavs

    def one(seed_key, params):
        key, k_init, k_reset = jax.random.split(seed_key, 3)
        _, env_state = real_env.reset(k_reset, params)
        policy = ppo.init_actor_critic(k_init, actor, critic, real_env.get_obs(env_state, params))
        buf = fusion.FusionBuffer.empty(cfg.buffer_capacity, fusion.ChannelSample.example(q, z))
        return slam_state.SlamState(
            policy=policy,
            env_state=env_state,
            buffer=buf,
            counts=jnp.zeros((2, q)),
            key=key,
            t_slot=jnp.zeros((), jnp.int32),
        )

    seed_keys = jnp.stack([jax.random.PRNGKey(s) for *_, s in members])
    init = jax.vmap(one)
    return (
        jax.eval_shape(init, seed_keys, real_params)
        if abstract
        else jax.jit(init)(seed_keys, real_params)
    )


def _example_twin(real_env, cfg: SlamConfig):
    """A twin of the right shapes (for building the learner; its values are never used)."""
    q, z = real_env.cfg.num_gus, real_env.cfg.num_uavs
    buf = fusion.FusionBuffer.empty(cfg.buffer_capacity, fusion.ChannelSample.example(q, z))
    fit = twin_fit.make_fit(
        float(real_env.cfg.area_size), cfg.grid_size, 0, cfg.motion_capacity, cfg.motion_modes
    )
    prior = models.DemandPosterior.prior(q, mean=1.0, strength=1.0)
    with jax.enable_x64(True):
        shapes = jax.eval_shape(lambda: fit(buf, jnp.zeros((2, q)), prior, None)[0])
    return jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)


__all__ = ["HISTORY_KEYS", "PHASES", "SlamResult", "SlamRun", "run_batch", "scenario_configs"]
