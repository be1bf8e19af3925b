"""DT-SLAM (Algorithm 1): deploy in the real env -> fuse samples -> refit the twin -> (R)PPO in the twin.

Two timescales. The outer loop is a Python loop over *rounds* (a handful, each a call of compiled
functions that are reused every round: new buffers and new twins are data, not new compiles):

1. ``deploy``: the current policy acts in the real environment for ``deploy_slots`` slots
   (a jitted ``lax.scan``); every LE-UAV report of a slot counts as one real interaction (the
   paper's "each information collection"); the reports enter the fusion buffer (21)-(22) and the
   served GUs' packet counts update the demand posterior.
2. ``fit``: the GPR channel map and EA-motion model are refitted to the buffer (23)-(26).
3. ``train``: PPO trains in the twin on ``num_envs`` parallel rollouts with r = r_c + kappa c (27)
   (kappa = 0 is DT-PPO), warm-starting from the deployed policy.

``ideal-ppo`` trains PPO directly in the real environment with ideal observations (true GU queues
and rates); every env step then costs Z real interactions.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

import jaxdt
from jaxdt import parallel, runs
from jaxdt.envs.twin import TwinModel, TwinUAV
from jaxdt.rl import checkpoint as ckpt
from jaxdt.rl import ppo
from jaxdt.twin import buffer as fusion
from jaxdt.twin import gpr, models

METHODS = ("dt-rppo", "dt-ppo", "ideal-ppo")


@dataclass(frozen=True)
class SlamConfig:
    """One DT-SLAM run. ``scenario``: ScenarioConfig overrides; ``ppo``: PPOConfig overrides."""

    method: str = "dt-rppo"
    scenario: dict = field(default_factory=dict)
    rounds: int = 6
    deploy_slots: int = 100  # real slots per round (x Z interactions)
    twin_timesteps: int = 60_000  # PPO env steps in the twin per round
    kappa: float = 0.5  # RPPO weight of the mismatch bonus (27); forced to 0 for dt-ppo
    buffer_capacity: int = 1024
    delta_min: float = 25.0  # fusion radius (m) of (21)
    window: int = 2000  # H_t, slots kept in the buffer
    grid_size: int = 40  # channel-map grid nodes per side
    gp_steps: int = 30  # L-BFGS iterations per refit (warm-started)
    motion_capacity: int = 128  # most recent EA transitions the motion GP keeps
    demand_forget: float = 0.98  # per-round discount of old demand evidence
    ppo: dict = field(default_factory=dict)
    seed: int = 0
    log: bool = True
    # Ideal PPO's budget in env steps (x Z real interactions); None = the DT methods' real budget
    # (rounds x deploy_slots slots), so the methods compare at equal real interactions.
    ideal_steps: int | None = None

    def __post_init__(self):
        def check(name, ok, expected):
            if not ok:
                raise ValueError(f"SlamConfig.{name}={getattr(self, name)!r} must be {expected}")

        check("method", self.method in METHODS, f"one of {list(METHODS)}")
        for name in ("rounds", "deploy_slots", "twin_timesteps", "buffer_capacity", "window", "gp_steps"):
            check(name, isinstance(getattr(self, name), int) and getattr(self, name) >= 1, "an integer >= 1")
        check("grid_size", isinstance(self.grid_size, int) and 4 <= self.grid_size <= 256, "an integer in [4, 256]")
        check("motion_capacity", isinstance(self.motion_capacity, int) and 8 <= self.motion_capacity <= 1024,
              "an integer in [8, 1024]")
        check("ideal_steps", self.ideal_steps is None or (isinstance(self.ideal_steps, int) and self.ideal_steps >= 1),
              "None or an integer >= 1")
        check("kappa", math.isfinite(self.kappa) and self.kappa >= 0, ">= 0")
        check("delta_min", math.isfinite(self.delta_min) and self.delta_min >= 0, ">= 0")
        check("demand_forget", 0.0 < self.demand_forget <= 1.0, "in (0, 1]")
        check("scenario", isinstance(self.scenario, dict), "a dict of ScenarioConfig overrides")
        check("ppo", isinstance(self.ppo, dict), "a dict of PPOConfig overrides")
        jaxdt.ScenarioConfig().replace(**self.scenario)  # validates the overrides now

    def ppo_config(self, env_steps: int, log_keys=("secure_throughput", "mismatch", "bonus")) -> ppo.PPOConfig:
        base = dict(
            num_envs=64, num_steps=50, num_minibatches=8, num_epochs=4, gamma=0.95,
            actor_lr=3e-4, critic_lr=1e-3, ent_coef=0.003, reward_scale=0.2, hidden_sizes=(128, 128),
            anneal_lr=False, log_info_keys=log_keys,
        )  # fmt: skip
        cfg = {**base, **self.ppo}
        cfg = {k: tuple(v) if isinstance(v, list) else v for k, v in cfg.items()}  # JSON lists
        batch = cfg["num_envs"] * cfg["num_steps"]
        return ppo.PPOConfig(total_timesteps=max(batch, (env_steps // batch) * batch), **cfg)


def _print(cfg: SlamConfig, msg: str) -> None:
    if cfg.log:
        print(msg, flush=True)


# --- the real-environment sampler -------------------------------------------------------------------


def real_slot(env, params, act, policy, state, key):
    """One slot of a deployed policy in a running env: act, step, and start a new episode after T.

    act(policy, obs, key) -> action. -> (state for the next slot, state after the step (before any
    reset), SlotOutcome, extras, action, Exogenous). Shared by the DT-SLAM sampler and the figures.
    """
    k_act, k_exo, k_reset = jax.random.split(key, 3)
    action = act(policy, env.get_obs(state, params), k_act)
    exo = env.sample_exogenous(k_exo, state, params)
    new, out, extras = env.transition(state, action, exo, params)
    _, fresh = env.reset_env(k_reset, params)
    done = new.time >= params.max_steps_in_episode
    after = jax.tree.map(lambda a, b: jnp.where(done, a, b), fresh, new)
    return after, new, out, extras, action, exo



def make_deploy(env, actor, head, cfg: SlamConfig):
    """Build ``deploy(key, policy, env_state, buf, counts, t0) -> (env_state, buf, counts, metrics)``.

    One real env (the deployed network). counts: [2, Q] packets observed and slots observed per
    GU. metrics: per-slot arrays [deploy_slots] of the real env's info scalars.
    """
    params = env.default_params
    ncfg = env.cfg

    def act(policy, obs, key):
        return head.to_action(actor.apply(policy, obs).sample(seed=key))

    def slot(carry, key):
        state, buf, counts, t, policy = carry
        after, new, out, extras, _, exo = real_slot(env, params, act, policy, state, key)
        # every LE-UAV reports what it measured this slot: eta(t) = {h(t), l_e(t)}
        payload = fusion.ChannelSample.from_slot(new.g2u_db, out.collected, state.ea_pos, new.uav_pos, new.ea_pos)
        buf = fusion.insert(buf, new.uav_pos, t, payload, cfg.delta_min, cfg.window)
        # served GUs report how many packets arrived this slot (the demand posterior's data)
        served = (jnp.sum(out.collected, axis=1) > 0).astype(jnp.float32)
        counts = counts + jnp.stack([served * exo.arrivals / params.packet_mbit, served])
        return (after, buf, counts, t + 1, policy), {k: extras[k] for k in ("secure_throughput", "throughput",
                                                                             "eavesdropped", "reward")}

    @jax.jit
    def deploy(key, policy, state, buf, counts, t0):
        (state, buf, counts, t, _), metrics = jax.lax.scan(
            slot, (state, buf, counts, t0, policy), jax.random.split(key, cfg.deploy_slots)
        )
        return state, buf, counts, metrics

    del ncfg
    return deploy


# Compiled functions are shared by every run with the same static configuration (seeds, methods
# and sweeps over data-valued parameters reuse one compile).
_CACHE: dict = {}


def _deploy_fn(env, pcfg: ppo.PPOConfig, slots: int, delta_min: float, window: int):
    key = ("deploy", env, pcfg, slots, delta_min, window)
    if key not in _CACHE:
        actor, _, head = ppo.make_actor_critic(pcfg, env, env.default_params)
        cfg = SlamConfig(deploy_slots=slots, delta_min=delta_min, window=window, log=False)
        _CACHE[key] = make_deploy(env, actor, head, cfg)
    return _CACHE[key]


def _train_fn(pcfg: ppo.PPOConfig, twin_env, example_params, mesh=None):
    key = ("train", pcfg, twin_env, mesh)
    if key not in _CACHE:
        _CACHE[key] = jax.jit(ppo.make_train(pcfg, twin_env, example_params, mesh=mesh))
    return _CACHE[key]


# --- refitting the twin ---------------------------------------------------------------------------


def fit_twin(buf: fusion.FusionBuffer, counts, demand_prior, env_cfg, cfg: SlamConfig, previous=None):
    """Fit the channel map and EA-motion GPRs to the buffer; the demand posterior from counts.

    -> (TwinModel, info dict with timings and the channel GPModel).
    """
    t0 = time.perf_counter()
    X, Y, mask = fusion.as_arrays(buf, lambda p: p.gains_db)
    init = None if previous is None else previous["gp_warm"]
    cmap, gp = models.fit_channel_map(
        np.asarray(X), np.asarray(Y), np.asarray(mask), env_cfg.area_size, cfg.grid_size,
        num_steps=cfg.gp_steps, init=init,
    )  # fmt: skip
    t1 = time.perf_counter()
    # EA motion: the most recent transitions, one per slot, fixed size motion_capacity
    keep = np.asarray(fusion.one_per_slot(buf))
    times = np.where(keep, np.asarray(buf.time), -1)
    idx = np.argsort(-times, kind="stable")[: cfg.motion_capacity]
    p = buf.payload
    mot = models.fit_motion(
        np.asarray(p.ea_prev)[idx], np.asarray(p.uav_positions)[idx], np.asarray(p.ea_pos)[idx],
        keep[idx], env_cfg.area_size, num_steps=cfg.gp_steps,
    )  # fmt: skip
    t2 = time.perf_counter()
    packets, slots = np.asarray(counts)
    demand = models.update_demand(demand_prior, jnp.asarray(packets), jnp.asarray(slots))
    twin = TwinModel(channel=cmap, motion=mot, demand=demand)
    return twin, {"channel_gp": gp, "gp_warm": gpr.warm_start(gp), "fit_channel_s": t1 - t0,
                  "fit_motion_s": t2 - t1, "samples": int(mask.sum())}  # fmt: skip


# --- the whole algorithm ----------------------------------------------------------------------------


def run(
    cfg: SlamConfig,
    callback: Callable[[dict], None] | None = None,
    progress: bool = False,
    *,
    mesh=None,
    checkpoint_dir=None,
    resume: bool = False,
) -> dict:
    """Run one method. -> {"interactions": [...], "secure_throughput": [...], ...} per round.

    progress: a tqdm bar over rounds (with ETA) on stderr.
    mesh: a ``jaxdt.parallel`` mesh: the twin rollouts and PPO minibatches are sharded over its
      devices (of one process, or of all processes after ``jax.distributed``). The real-env
      sampler and the GP fits are small and run, identically, in every process.
    checkpoint_dir: after every round the whole DT-SLAM state (policy, real env state, fusion
      buffer, demand counts, RNG key, GP warm start, history) is saved there (by process 0);
      ``resume=True`` continues from it, exactly as the uninterrupted run would have.
    """
    if cfg.method == "ideal-ppo":
        return run_ideal(cfg, callback)
    real_env, real_params = jaxdt.make("SecureUAV-v0", **cfg.scenario)
    twin_env = TwinUAV(real_env.cfg)
    kappa = cfg.kappa if cfg.method == "dt-rppo" else 0.0
    pcfg = cfg.ppo_config(cfg.twin_timesteps)
    # kappa enters as data (the twin's mismatch weights), not as a PPO constant: DT-PPO, DT-RPPO
    # and every kappa share one compiled learner.
    pcfg = dataclasses.replace(pcfg, bonus_info_key="bonus", bonus_coef=1.0)
    actor, critic, head = ppo.make_actor_critic(pcfg, real_env, real_params)
    deploy = _deploy_fn(real_env, pcfg, cfg.deploy_slots, cfg.delta_min, cfg.window)
    key = jax.random.PRNGKey(cfg.seed)
    key, k_init, k_reset = jax.random.split(key, 3)
    _, state = real_env.reset(k_reset, real_params)
    obs0 = real_env.get_obs(state, real_params)
    policy = ppo.init_actor_critic(k_init, actor, critic, obs0)
    z = real_env.cfg.num_uavs
    buf = fusion.FusionBuffer.empty(cfg.buffer_capacity, fusion.ChannelSample.example(real_env.cfg.num_gus, z))
    counts = jnp.zeros((2, real_env.cfg.num_gus))
    prior = models.DemandPosterior.prior(real_env.cfg.num_gus, mean=1.0, strength=1.0)
    train = None
    history = {"method": cfg.method, "interactions": [], "secure_throughput": [], "throughput": [],
               "eavesdropped": [], "samples": [], "fit_s": [], "train_s": [], "twin_return": [],
               "twin_mismatch": [], "twin_bonus": [], "channel_error_db": []}  # fmt: skip
    previous = None
    t_slot = jnp.zeros((), jnp.int32)
    interactions = 0
    first = 0
    loop = {"policy": policy, "state": state, "buf": buf, "counts": counts, "key": key, "t_slot": t_slot}
    if resume:
        if checkpoint_dir is None or not has_checkpoint(checkpoint_dir):
            raise FileNotFoundError(f"no DT-SLAM checkpoint to resume in {checkpoint_dir!r}")
        loop, meta = load_checkpoint(checkpoint_dir, loop, cfg)
        policy, state, buf, counts, key, t_slot = (loop[k] for k in ("policy", "state", "buf", "counts", "key", "t_slot"))
        history, interactions, first = meta["history"], meta["interactions"], meta["round"] + 1
        previous = {"gp_warm": meta["gp_warm"]}
        _print(cfg, f"[{cfg.method}] resumed after round {first}/{cfg.rounds} from {checkpoint_dir}")
    bar = tqdm(total=cfg.rounds, initial=first, desc=cfg.method, unit="round", disable=not progress)
    for r in range(first, cfg.rounds):
        key, k_dep, k_train = jax.random.split(key, 3)
        state, buf, counts_new, metrics = deploy(k_dep, policy["actor"], state, buf, counts, t_slot)
        t_slot = t_slot + cfg.deploy_slots
        interactions += cfg.deploy_slots * z
        counts = counts_new
        history["interactions"].append(interactions)
        for k in ("secure_throughput", "throughput", "eavesdropped"):
            history[k].append(float(jnp.mean(metrics[k])))
        # intra-DT update
        twin, fit = fit_twin(buf, counts, prior, real_env.cfg, cfg, previous)
        twin = twin.replace(kappa=jnp.asarray(kappa, jnp.float32))
        previous = fit
        history["samples"].append(fit["samples"])
        history["fit_s"].append(fit["fit_channel_s"] + fit["fit_motion_s"])
        history["channel_error_db"].append(channel_error_db(twin, real_params, key))
        # inter-DT learning
        twin_params = twin_env.make_params(real_env.cfg, twin)
        if train is None:
            train = _train_fn(pcfg, twin_env, twin_params, mesh)
        t0 = time.perf_counter()
        if mesh is None:
            out = train(k_train, twin_params, policy)
        else:  # global arrays over every process's devices in, host values out
            out = train(*parallel.put_replicated((k_train, twin_params, policy), mesh))
        out = {"metrics": parallel.to_host(out["metrics"]), "policy": parallel.to_host(out["train_state"].params)}
        policy = jax.tree.map(jnp.asarray, out["policy"])
        history["train_s"].append(time.perf_counter() - t0)
        history["twin_return"].append(float(out["metrics"]["episode_return"][-1]))
        history["twin_mismatch"].append(float(np.mean(out["metrics"]["mismatch"])))
        history["twin_bonus"].append(float(np.mean(out["metrics"]["bonus"])))
        row = {k: v[-1] for k, v in history.items() if isinstance(v, list) and v}
        _print(cfg, f"[{cfg.method}] round {r + 1}/{cfg.rounds}: interactions {interactions:6d}  "
                    f"real secure throughput {row['secure_throughput']:7.3f} Mbit/slot  "
                    f"samples {row['samples']:4d}  channel err {row['channel_error_db']:5.2f} dB  "
                    f"fit {row['fit_s']:5.1f}s train {row['train_s']:5.1f}s")  # fmt: skip
        if checkpoint_dir is not None and parallel.is_primary():
            loop = {"policy": policy, "state": state, "buf": buf, "counts": counts, "key": key, "t_slot": t_slot}
            save_checkpoint(checkpoint_dir, loop, {"round": r, "interactions": interactions, "history": history,
                                                   "gp_warm": fit["gp_warm"]}, cfg)  # fmt: skip
        bar.set_postfix(secure=f"{row['secure_throughput']:.2f}", samples=row["samples"])
        bar.update()
        if callback is not None:
            callback(row)
    bar.close()
    history["policy"] = policy
    history["buffer"] = buf
    history["twin"] = twin if first < cfg.rounds else None
    return history


# --- checkpoints of the whole algorithm ---------------------------------------------------------


def has_checkpoint(folder) -> bool:
    return (pathlib.Path(folder) / "progress.json").is_file()


def save_checkpoint(folder, loop: dict, meta: dict, cfg: SlamConfig) -> None:
    """Arrays (policy, env state, buffer, counts, key, slot) with orbax; round, history and the
    GP warm start (float64, exact in JSON) in progress.json -- written last, so a checkpoint that
    has a progress.json is complete."""
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    ckpt.save(folder / "arrays", loop)
    (params, x_scale, y_std) = meta["gp_warm"]
    warm = {"amplitude": float(params.amplitude), "length_scale": float(params.length_scale),
            "noise": float(params.noise), "x_scale": float(x_scale), "y_std": np.asarray(y_std).tolist()}  # fmt: skip
    body = {"round": meta["round"], "interactions": meta["interactions"], "history": meta["history"],
            "gp_warm": warm, "config": json.loads(_comparable(cfg))}  # fmt: skip
    tmp = folder / "progress.json.tmp"
    tmp.write_text(json.dumps(body))
    tmp.replace(folder / "progress.json")


def load_checkpoint(folder, like: dict, cfg: SlamConfig) -> tuple[dict, dict]:
    """-> (arrays in the structure of ``like``, meta with gp_warm as fit's warm start)."""
    folder = pathlib.Path(folder)
    meta = json.loads((folder / "progress.json").read_text())
    if _comparable(meta["config"]) != _comparable(cfg):
        raise ValueError(f"the checkpoint in {folder} was written by a different configuration "
                         "(only rounds and log may change on resume)")  # fmt: skip
    loop = ckpt.restore(folder / "arrays", like)
    w = meta["gp_warm"]
    f64 = lambda v: np.asarray(v, np.float64)  # noqa: E731
    meta["gp_warm"] = (gpr.GPParams(f64(w["amplitude"]), f64(w["length_scale"]), f64(w["noise"])),
                       f64(w["x_scale"]), f64(w["y_std"]))  # fmt: skip
    return loop, meta


def _comparable(cfg) -> str:
    """A config as canonical JSON without the fields a resume may change."""
    d = cfg if isinstance(cfg, dict) else runs.to_jsonable(cfg)
    return json.dumps({k: v for k, v in d.items() if k not in ("rounds", "log")}, sort_keys=True)


def channel_error_db(twin: TwinModel, real_params, key, num: int = 512) -> float:
    """Mean |true - twin| (dB) of the channel map over uniform points (fading-free truth)."""
    from jaxdt.envs.world import fading_free_gain_db

    pts = jax.random.uniform(key, (num, 2)) * real_params.area_size
    true_db = fading_free_gain_db(real_params.world, pts, real_params).T  # [Q, P], as the twin's map
    pred, _ = models.query_channel(twin.channel, pts)
    return float(jnp.mean(jnp.abs(true_db - pred)))


def ideal_ppo_config(cfg: SlamConfig) -> ppo.PPOConfig:
    """Ideal PPO's learner: small batches (it trains on real slots), by default the same
    real-interaction budget as the DT methods (``cfg.ideal_steps`` env steps otherwise)."""
    budget = cfg.ideal_steps or cfg.rounds * cfg.deploy_slots
    pcfg = cfg.ppo_config(budget, log_keys=("secure_throughput",))
    pcfg = dataclasses.replace(pcfg, num_envs=min(pcfg.num_envs, 4), num_steps=min(pcfg.num_steps, 25),
                               num_minibatches=2)  # fmt: skip
    return dataclasses.replace(pcfg, total_timesteps=max(pcfg.batch_size, budget // pcfg.batch_size * pcfg.batch_size))


def run_ideal(cfg: SlamConfig, callback=None) -> dict:
    """Ideal PPO: PPO in the real env with ideal observations; Z interactions per env step."""
    env, params = jaxdt.make("SecureUAV-v0", observation="ideal", **cfg.scenario)
    z = env.cfg.num_uavs
    pcfg = ideal_ppo_config(cfg)
    t0 = time.perf_counter()
    out = jax.jit(ppo.make_train(pcfg, env, params))(jax.random.PRNGKey(cfg.seed))
    st = np.asarray(out["metrics"]["secure_throughput"])
    steps = np.asarray(out["metrics"]["timesteps"])
    history = {"method": "ideal-ppo", "interactions": (steps * z).tolist(), "secure_throughput": st.tolist(),
               "train_s": [time.perf_counter() - t0], "policy": out["train_state"].params}  # fmt: skip
    # NOTE: "policy" (and "buffer"/"twin" for the DT methods) are pytrees, not JSON: pop before saving
    _print(cfg, f"[ideal-ppo] {int(steps[-1] * z)} interactions: real secure throughput {st[-1]:.3f} Mbit/slot")
    if callback is not None:
        callback({"interactions": int(steps[-1] * z), "secure_throughput": float(st[-1])})
    return history


def summary(history: dict) -> dict[str, Any]:
    """Final value (mean of the last 3 points) and the interactions after which the curve's trailing
    3-point mean first reaches 95% of it (NaN if the final value is not positive)."""
    y = np.asarray(history["secure_throughput"], float)
    x = np.asarray(history["interactions"], float)
    smooth = trailing_mean(y, 3)
    final = float(smooth[-1])
    reach = x[np.argmax(smooth >= 0.95 * final)] if final > 0 else float("nan")
    return {"final_secure_throughput": final, "interactions_to_95pct": float(reach)}


def trailing_mean(y, window: int) -> np.ndarray:
    """mean(y[max(0, i - window + 1) : i + 1]) for every i (no look-ahead, no edge bias)."""
    y = np.asarray(y, float)
    c = np.cumsum(np.concatenate([[0.0], y]))
    i = np.arange(1, len(y) + 1)
    lo = np.maximum(0, i - window)
    return (c[i] - c[lo]) / (i - lo)


def interactions_to_reach(history: dict, level: float, window: int = 3) -> float:
    """First interaction count at which the trailing mean reaches ``level`` (NaN if never)."""
    smooth = trailing_mean(history["secure_throughput"], window)
    hit = smooth >= level
    return float(np.asarray(history["interactions"], float)[np.argmax(hit)]) if hit.any() else float("nan")


def twin_fidelity(history: dict, cfg: SlamConfig, slots: int = 200, seed: int = 99) -> dict:
    """How faithful the final twin is, per modelled variable and end to end.

    * channel: the paper's relative error and the mean |error| (dB) of the channel map against
      the fading-free truth at uniform points;
    * demand: relative error of the posterior mean arrival rate vs the true rate averaged over
      an episode;
    * EA motion: mean error (m) of the motion model's one-slot prediction on fresh real slots;
    * secure throughput: the same policy deployed for ``slots`` slots in the real env and in the
      twin (same key) -> both means and their relative gap.
    """
    from jaxdt.envs.world import arrival_rate, fading_free_gain_db
    from jaxdt.experiments import common

    env, params = jaxdt.make("SecureUAV-v0", **cfg.scenario)
    twin = history["twin"]
    key = jax.random.PRNGKey(seed)
    pts = jax.random.uniform(key, (1024, 2)) * params.area_size
    true_db = fading_free_gain_db(params.world, pts, params).T  # [Q, P], as the twin's map
    pred_db, _ = models.query_channel(twin.channel, pts)
    true_rate = jnp.mean(jax.vmap(lambda t: arrival_rate(params.world, t, params))(
        jnp.arange(env.cfg.episode_length)), axis=0)  # fmt: skip
    pcfg = cfg.ppo_config(cfg.twin_timesteps)
    act = common.make_policy_fn(env, params, pcfg)
    policy = history["policy"]["actor"]
    real = common.deploy_traces(env, params, act, policy, key, slots)
    twin_env = TwinUAV(env.cfg)
    tparams = twin_env.make_params(env.cfg, twin)
    sim = common.deploy_traces(twin_env, tparams, act, policy, key, slots)
    # EA motion on the real slots just deployed: predict each step from the previous position
    ea_prev = np.concatenate([real["ea_pos"][:1], real["ea_pos"][:-1]])
    pred = jax.vmap(lambda e, u: models.predict_motion(twin.motion, e, u, params.area_size)[0])(
        jnp.asarray(ea_prev[1:]), jnp.asarray(real["uav_pos"][1:]))  # fmt: skip
    motion_err = np.linalg.norm(np.asarray(ea_prev[1:] + np.asarray(pred)) - real["ea_pos"][1:], axis=1)
    r_real, r_twin = float(real["secure_throughput"].mean()), float(sim["secure_throughput"].mean())
    return {
        "channel_relative_error": float(models.relative_error(true_db, pred_db)),
        "channel_mean_abs_db": float(jnp.mean(jnp.abs(true_db - pred_db))),
        "demand_relative_error": float(models.relative_error(true_rate, twin.demand.mean)),
        "ea_motion_mean_error_m": float(motion_err.mean()),
        "secure_throughput_real": r_real,
        "secure_throughput_twin": r_twin,
        "secure_throughput_gap": abs(r_twin - r_real) / max(abs(r_real), 1e-9),
        "throughput_real": float(real["throughput"].mean()),
        "throughput_twin": float(sim["throughput"].mean()),
        "eavesdropped_real": float(real["eavesdropped"].mean()),
        "eavesdropped_twin": float(sim["eavesdropped"].mean()),
    }
