"""Multi-stage Stackelberg training (Sec. IV; Fig. "DT improves the learning performance" (b)).

The LE-UAVs (leader) and the EA-UAV (follower) take turns: in a *leader phase* the LE-UAVs learn
with PPO against the current follower policy (``LeaderView``); in a *follower phase* the EA-UAV
learns with PPO against the current leader (``FollowerView``). Each phase warm-starts its side
from that side's previous networks (fresh optimiser). The opponent's policy parameters are data
in the view's params, so every phase of a side reuses one compiled ``train``.

Seeds run as one batch: every phase (both learners, the evaluations, the best-response
diagnostic) is ``jax.vmap`` of the compiled pieces over a leading seed axis, so S seeds are one
program per phase instead of S runs one after another. Only the phases are a Python loop (they
alternate sides, i.e. they call different programs). ``train_stackelberg`` is the S = 1 case.

    runs = train_stackelberg_batch(StackelbergConfig(phases=3), seed_keys(4))  # 4 dicts
    out = train_stackelberg(StackelbergConfig(phases=3), jax.random.PRNGKey(0))  # == runs[0]
    out["curves"]["leader_reward"], out["curves"]["follower_reward"]   # per PPO update
    out["equilibrium"]["leader"]["gain"], out["equilibrium"]["follower"]["gain"]

Curves are per PPO update of whichever side is learning, on a common x axis (training env
steps, both sides together): mean per-slot reward r_c (18) of the LE-UAVs and (19) of the
EA-UAV in that update's rollouts. After every phase both policies are evaluated on fixed
rollouts (the same keys every time: common random numbers).

The equilibrium diagnostic: from the final pair (L, F), train ONE more phase for each side
against the fixed final opponent (a best-response step), L -> L' and F -> F', and compare on the
fixed evaluation rollouts: gain_leader = U_l(L', F) - U_l(L, F), gain_follower = U_e(F', L) -
U_e(F, L) (mean per-slot rewards), their relative gains, and the paired standard errors over
the evaluation envs. At a Stackelberg (here: alternating best-response) equilibrium neither side
gains more than noise.

Policies: the actor of ``jaxdt.rl.ppo.make_actor_critic``; a side acts on the opponent's view
by sampling (as during its own PPO rollouts) or, with ``*_deterministic``, by the mode.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import jaxdt
from jaxdt import validation
from jaxdt.envs.views import FollowerView, LeaderView
from jaxdt.rl import ppo
from jaxdt.rl.networks import Actor
from jaxdt.rollout import PolicyAct

LOG_KEYS = ("leader_reward", "ea_reward", "secure_throughput", "eavesdropped")

# PPO defaults of each side (overridden by StackelbergConfig.leader_ppo / follower_ppo)
# a table: one row per line reads better than one item per line
LEADER_PPO = dict(
    num_envs=64, num_steps=50, num_minibatches=8, num_epochs=4, gamma=0.95, actor_lr=3e-4,
    critic_lr=1e-3, ent_coef=0.003, reward_scale=0.2, hidden_sizes=(128, 128), anneal_lr=False,
)  # fmt: skip
# a table: one row per line reads better than one item per line
FOLLOWER_PPO = dict(
    num_envs=64, num_steps=50, num_minibatches=8, num_epochs=4, gamma=0.95, actor_lr=3e-4,
    critic_lr=1e-3, ent_coef=0.0, reward_scale=0.2, hidden_sizes=(64, 64), anneal_lr=False,
)  # fmt: skip


@dataclass(frozen=True)
class StackelbergConfig:
    """Alternating best responses. ``scenario``: ScenarioConfig overrides (``jam_scheme`` picks
    mode_switching / fixed_jamming / no_jamming; ``follower`` is forced to "learned");
    ``leader_ppo`` / ``follower_ppo``: PPOConfig overrides of each side."""

    scenario: dict = field(default_factory=dict)
    phases: int = 3  # leader phases = follower phases
    leader_timesteps: int = 64_000  # env steps per leader phase
    follower_timesteps: int = 32_000  # env steps per follower phase
    leader_ppo: dict = field(default_factory=dict)
    follower_ppo: dict = field(default_factory=dict)
    leader_deterministic: bool = False  # how the leader acts in the follower's view / evaluation
    follower_deterministic: bool = False
    eval_envs: int = 32  # fixed evaluation rollouts: eval_envs envs x eval_episodes episodes
    eval_episodes: int = 1
    diagnostic: bool = True  # the extra best-response phase of each side at the end
    log: bool = True

    def __post_init__(self):
        def check(name, ok, expected):
            validation.check("StackelbergConfig", name, getattr(self, name), ok, expected)

        for name in (
            "phases",
            "leader_timesteps",
            "follower_timesteps",
            "eval_envs",
            "eval_episodes",
        ):
            value = getattr(self, name)
            check(
                name,
                isinstance(value, int) and not isinstance(value, bool) and value >= 1,
                "an integer >= 1",
            )
        for name in ("leader_deterministic", "follower_deterministic", "diagnostic", "log"):
            check(name, isinstance(getattr(self, name), bool), "a bool")
        check("scenario", isinstance(self.scenario, dict), "a dict of ScenarioConfig overrides")
        check("leader_ppo", isinstance(self.leader_ppo, dict), "a dict of PPOConfig overrides")
        check("follower_ppo", isinstance(self.follower_ppo, dict), "a dict of PPOConfig overrides")
        self.scenario_config()  # validates the overrides now
        self.ppo_config("leader")
        self.ppo_config("follower")

    def scenario_config(self) -> jaxdt.ScenarioConfig:
        return jaxdt.ScenarioConfig().replace(**{**self.scenario, "follower": "learned"})

    def ppo_config(self, side: str) -> ppo.PPOConfig:
        """PPOConfig of ``side`` ("leader" / "follower"), total_timesteps = whole updates."""
        base, extra, steps = (
            (LEADER_PPO, self.leader_ppo, self.leader_timesteps)
            if side == "leader"
            else (FOLLOWER_PPO, self.follower_ppo, self.follower_timesteps)
        )
        cfg = {**base, **extra, "log_info_keys": LOG_KEYS}
        cfg = {k: tuple(v) if isinstance(v, list) else v for k, v in cfg.items()}  # JSON lists
        batch = cfg["num_envs"] * cfg["num_steps"]
        return ppo.PPOConfig(total_timesteps=max(batch, (steps // batch) * batch), **cfg)


# --- policies as functions of (params, obs, key) ------------------------------------------------
def policy_act(pcfg: ppo.PPOConfig, action_space, deterministic: bool) -> PolicyAct:
    from jaxdt.rl.distributions import make_distribution_head

    head = make_distribution_head(action_space, pcfg.init_log_std)
    return PolicyAct(Actor(head, pcfg.hidden_sizes, pcfg.activation), head, deterministic)


# --- the compiled pieces, shared by every run with the same static configuration ----------------
_CACHE: dict = {}


@dataclass(frozen=True)
class Game:
    """Both views, their PPO configs, their base params and the compiled functions.

    The compiled functions are batched over a leading seed axis S (``jax.vmap`` inside
    ``jax.jit``): per seed its key, the opponent's actor and the learner's own networks; the
    base params (the scenario, with the jamming scheme as data) are shared by the batch.

    - ``train_leader(keys [S, 2], leader_params, follower actors [S, ...], leader nets [S, ...])
      -> {"train_state", "metrics"}`` with a leading S on every leaf (metrics [S, num_updates]);
    - ``train_follower(keys, follower_params, leader actors [S, ...], follower nets [S, ...])``
      likewise;
    - ``evaluate(leader actors [S, ...], follower actors [S, ...], leader_params, keys [S, 2])
      -> dict of [S, eval_envs]`` per-env means (``make_evaluate``, per seed).

    One compile per side and batch size S; opponents, seeds and schemes are data.
    """

    leader_view: LeaderView
    follower_view: FollowerView
    leader_pcfg: ppo.PPOConfig
    follower_pcfg: ppo.PPOConfig
    leader_params: Any  # EnvParams of the scenario (follower_params: None; filled per phase)
    follower_params: Any  # FollowerParams of the scenario (leader_params: None)
    train_leader: Any  # jit(vmap(train)) over seeds, see above
    train_follower: Any
    evaluate: Any  # jit(vmap(evaluate)) over seeds

    def leader_env_params(self, follower_actor):
        return self.leader_params.replace(follower_params=follower_actor)

    def follower_env_params(self, leader_actor):
        return self.follower_params.replace(leader_params=leader_actor)


def make_game(cfg: StackelbergConfig) -> Game:
    """The views, compiled learners and params of ``cfg``.

    The compiled functions are cached by the static parts of the configuration; the jamming
    scheme is data (EnvParams.jam_scheme), so the three schemes share one compile per side.
    """
    scenario = cfg.scenario_config()
    static = scenario.replace(jam_scheme="mode_switching", fixed_jammer=0)
    lp, fp = cfg.ppo_config("leader"), cfg.ppo_config("follower")
    from jaxdt.envs import actions
    from jaxdt.spaces import Box

    leader_act = policy_act(lp, actions.action_space(scenario), cfg.leader_deterministic)
    follower_act = policy_act(fp, Box(-1.0, 1.0, (2,)), cfg.follower_deterministic)
    key = (static, lp, fp, leader_act, follower_act, cfg.eval_envs, cfg.eval_episodes)
    if key not in _CACHE:
        leader_view = LeaderView(static, follower_act)
        follower_view = FollowerView(static, leader_act)
        leader_params = leader_view.make_params(static)
        follower_params = follower_view.make_params(static)
        # example opponents: only their shapes matter (the values passed per phase are traced)
        f_nets = init_side(jax.random.PRNGKey(0), fp, follower_view, follower_params)
        l_nets = init_side(jax.random.PRNGKey(0), lp, leader_view, leader_params)
        train_leader = batch_over_seeds(
            ppo.make_train(lp, leader_view, leader_params.replace(follower_params=f_nets["actor"])),
            "follower_params",
        )
        train_follower = batch_over_seeds(
            ppo.make_train(
                fp, follower_view, follower_params.replace(leader_params=l_nets["actor"])
            ),
            "leader_params",
        )
        slots = cfg.eval_episodes * scenario.episode_length
        evaluate = jax.jit(
            jax.vmap(
                make_evaluate(leader_view, leader_act, cfg.eval_envs, slots),
                in_axes=(0, 0, None, 0),
            )
        )
        _CACHE[key] = Game(
            leader_view,
            follower_view,
            lp,
            fp,
            leader_params,
            follower_params,
            train_leader,
            train_follower,
            evaluate,
        )
    game = _CACHE[key]
    return dataclasses.replace(
        game,
        leader_params=game.leader_view.make_params(scenario),
        follower_params=game.follower_view.make_params(scenario),
    )


def batch_over_seeds(train, opponent: str):
    """``train`` (of ``ppo.make_train``) -> jit(vmap) over seeds of
    ``(keys [S, 2], base params, opponent actors [S, ...], init nets [S, ...])``.

    The opponent's actor goes into the field ``opponent`` of the base params inside the
    vmapped function, so the base params stay unbatched (shared by the batch) while each seed
    trains against its own opponent. Only the train state and the metrics come back: the
    runner's envs are not needed after a phase (the next one resets them).
    """

    def one(key, base, opponent_actor, init_params):
        out = train(key, base.replace(**{opponent: opponent_actor}), init_params)
        return {"train_state": out["train_state"], "metrics": out["metrics"]}

    return jax.jit(jax.vmap(one, in_axes=(0, None, 0, 0)))


def seed_keys(seeds: int, start: int = 0) -> jax.Array:
    """[seeds, 2] keys ``PRNGKey(start + i)``: the batch whose seed i is the single run with
    ``PRNGKey(start + i)``."""
    return jax.vmap(jax.random.PRNGKey)(jnp.arange(start, start + seeds))


def init_side(key, pcfg: ppo.PPOConfig, view, params) -> dict:
    """Fresh ``{"actor", "critic"}`` networks of one side for ``view`` (of ``view.obs_size``)."""
    actor, critic, _ = ppo.make_actor_critic(pcfg, view, params)
    return ppo.init_actor_critic(key, actor, critic, jnp.zeros((view.obs_size,), jnp.float32))


def make_evaluate(leader_view: LeaderView, leader_act: PolicyAct, num_envs: int, slots: int):
    """-> jit(evaluate(leader_actor, follower_actor, params, key) -> dict of [num_envs] means).

    ``num_envs`` games of ``slots`` slots from ``key`` (auto-reset after T) in the leader's
    view with ``params`` (EnvParams; follower_params are replaced by ``follower_actor``); the
    per-slot means per env of leader_reward (18), follower_reward (19), secure_throughput and
    eavesdropped.
    """
    step = jax.vmap(leader_view.step, in_axes=(0, 0, 0, None))
    act = jax.vmap(leader_act, in_axes=(None, 0, 0))

    @jax.jit
    def evaluate(leader_actor, follower_actor, params, key):
        p = params.replace(follower_params=follower_actor)
        k_reset, k_run = jax.random.split(key)
        obs, state = jax.vmap(leader_view.reset, in_axes=(0, None))(
            jax.random.split(k_reset, num_envs), p
        )

        def slot(carry, k):
            obs, state = carry
            k_act, k_env = jax.random.split(k)
            action = act(leader_actor, obs, jax.random.split(k_act, num_envs))
            obs, state, reward, _, _, info = step(
                jax.random.split(k_env, num_envs), state, action, p
            )
            out = {
                "leader_reward": reward,
                "follower_reward": info["ea_reward"],
                "secure_throughput": info["secure_throughput"],
                "eavesdropped": info["eavesdropped"],
            }
            return (obs, state), out

        _, per_slot = jax.lax.scan(slot, (obs, state), jax.random.split(k_run, slots))
        return jax.tree.map(lambda x: x.mean(axis=0), per_slot)

    return evaluate


def summarise(per_env: dict) -> dict[str, float]:
    return {k: float(np.mean(v)) for k, v in per_env.items()}


def paired_gain(before: np.ndarray, after: np.ndarray) -> dict[str, float]:
    """after - before of per-env means on the same rollouts: gain, relative gain, paired s.e."""
    before, after = np.asarray(before, float), np.asarray(after, float)
    diff = after - before
    b = float(before.mean())
    se = float(diff.std(ddof=1) / math.sqrt(diff.size)) if diff.size > 1 else math.nan
    gain = float(diff.mean())
    return {
        "before": b,
        "after": float(after.mean()),
        "gain": gain,
        "relative_gain": gain / max(abs(b), 1e-9),
        "gain_se": se,
    }


# --- the alternation --------------------------------------------------------------------------------
CURVE_FIELDS = (
    "leader_reward",
    "follower_reward",
    "secure_throughput",
    "eavesdropped",
    "episode_return",
)


def split_seeds(tree, seeds: int) -> list:
    """A pytree with a leading seed axis -> one pytree per seed (host-side slicing only)."""
    return [jax.tree.map(lambda x, s=s: x[s], tree) for s in range(seeds)]


def _split_keys(keys: jax.Array, num: int) -> list[jax.Array]:
    """[S, 2] keys -> ``num`` arrays [S, 2]: per seed what ``jax.random.split(key, num)`` gives."""
    split = jax.vmap(lambda k: jax.random.split(k, num))(keys)  # [S, num, 2]
    return [split[:, i] for i in range(num)]


def _check_keys(keys) -> int:
    """The batch size S of ``keys`` ([S, 2] raw keys or [S] typed keys)."""
    typed = jnp.issubdtype(keys.dtype, jax.dtypes.prng_key)
    ok = (keys.ndim == 1) if typed else (keys.ndim == 2 and keys.shape[-1] == 2)
    if not ok or keys.shape[0] < 1:
        raise ValueError(
            f"train_stackelberg_batch: keys must be [S, 2] PRNG keys with S >= 1 (one per seed, "
            f"e.g. seed_keys(S)), got shape {tuple(keys.shape)}"
        )
    return int(keys.shape[0])


def train_stackelberg(cfg: StackelbergConfig, key: jax.Array | None = None) -> dict:
    """One seed: ``train_stackelberg_batch(cfg, key[None])[0]`` (see there for the result)."""
    key = jax.random.PRNGKey(0) if key is None else key
    return train_stackelberg_batch(cfg, key[None])[0]


def train_stackelberg_batch(cfg: StackelbergConfig, keys: jax.Array) -> list[dict]:
    """Alternate ``cfg.phases`` leader and follower phases (leader first), then the diagnostic,
    for S seeds at once: ``keys`` [S, 2] (``seed_keys(S)`` for PRNGKey(0..S-1)).

    Seed s starts exactly as a single run with ``keys[s]`` would on its own (the same key
    splits, so the same initial networks, evaluation rollouts and phase keys); the batch only
    moves the seed loop inside the compiled programs.

    -> S dicts, one per seed, each {"curves": per-update lists (step, phase, side,
    leader_reward, follower_reward, secure_throughput, eavesdropped, episode_return), "phases":
    one dict per phase (side, start/end step, evaluation after it, seconds), "initial_eval": the
    evaluation of the untrained pair, "equilibrium": the best-response gains (None unless
    cfg.diagnostic), "leader_params", "follower_params": final networks ({"actor", "critic"}
    pytrees, not JSON), "config"}. Evaluations (``make_evaluate``) are per-slot means over fixed
    rollouts. A phase's "seconds" is the wall time of that phase for the whole batch (the same
    in every seed's dict).
    """
    seeds = _check_keys(keys)
    game = make_game(cfg)
    keys, k_l, k_f, k_eval = _split_keys(keys, 4)
    leader = jax.vmap(
        lambda k: init_side(k, game.leader_pcfg, game.leader_view, game.leader_params)
    )(k_l)
    follower = jax.vmap(
        lambda k: init_side(k, game.follower_pcfg, game.follower_view, game.follower_params)
    )(k_f)

    shared = {"step": [], "phase": [], "side": []}
    values = {k: np.zeros((seeds, 0)) for k in CURVE_FIELDS}  # [S, updates so far]
    phases: list[dict] = []  # per phase: side, steps, seconds, "eval": dict of [S] means
    step = 0

    def run_phase(side, k, leader, follower):
        if side == "leader":
            return game.train_leader(k, game.leader_params, follower["actor"], leader)
        return game.train_follower(k, game.follower_params, leader["actor"], follower)

    def evaluate(leader, follower):
        """-> dict of [S, eval_envs] per-env means."""
        return jax.tree.map(
            np.asarray,
            game.evaluate(leader["actor"], follower["actor"], game.leader_params, k_eval),
        )

    def means(per_env):
        return {k: v.mean(axis=-1) for k, v in per_env.items()}  # [S]

    initial = means(evaluate(leader, follower))
    for index in range(2 * cfg.phases):
        side = "leader" if index % 2 == 0 else "follower"
        keys, k = _split_keys(keys, 2)
        t0 = time.perf_counter()
        out = run_phase(side, k, leader, follower)
        new = jax.block_until_ready(out["train_state"].params)
        seconds = time.perf_counter() - t0
        if side == "leader":
            leader = new
        else:
            follower = new
        m = jax.tree.map(np.asarray, out["metrics"])  # [S, num_updates]
        timesteps = m["timesteps"][0]  # the same in every seed
        start = step
        step += int(timesteps[-1])
        shared["step"] += (start + timesteps).tolist()
        shared["phase"] += [index] * len(timesteps)
        shared["side"] += [side] * len(timesteps)
        m["follower_reward"] = m["ea_reward"]
        values = {k: np.concatenate([values[k], m[k]], axis=1) for k in CURVE_FIELDS}
        ev = means(evaluate(leader, follower))
        phases.append(
            {
                "index": index,
                "side": side,
                "start_step": start,
                "end_step": step,
                "seconds": seconds,
                "eval": ev,
            }
        )
        if cfg.log:
            of = f" (mean of {seeds} seeds)" if seeds > 1 else ""
            print(
                f"[stackelberg] phase {index + 1}/{2 * cfg.phases} ({side:8s}) steps {step:8d}  "
                f"leader {ev['leader_reward'].mean():8.3f}  "
                f"follower {ev['follower_reward'].mean():7.3f}  "
                f"secure {ev['secure_throughput'].mean():7.3f}  {seconds:5.1f}s{of}",
                flush=True,
            )

    equilibrium = [None] * seeds
    if cfg.diagnostic:
        equilibrium = best_response_gains(game, leader, follower, evaluate, run_phase, keys)
        if cfg.log:
            lg = np.mean([e["leader"]["gain"] for e in equilibrium])
            lr = np.mean([e["leader"]["relative_gain"] for e in equilibrium])
            fg = np.mean([e["follower"]["gain"] for e in equilibrium])
            fr = np.mean([e["follower"]["relative_gain"] for e in equilibrium])
            print(
                f"[stackelberg] one more best response: leader {lg:+.3f} ({100 * lr:+.1f}%)"
                f"  follower {fg:+.3f} ({100 * fr:+.1f}%)",
                flush=True,
            )

    def row(tree, s):
        return {k: float(v[s]) for k, v in tree.items()}

    leaders, followers = split_seeds(leader, seeds), split_seeds(follower, seeds)
    return [
        {
            "curves": {
                **{k: list(v) for k, v in shared.items()},
                **{k: values[k][s].tolist() for k in CURVE_FIELDS},
            },
            "phases": [{**p, "eval": row(p["eval"], s)} for p in phases],
            "initial_eval": row(initial, s),
            "equilibrium": equilibrium[s],
            "leader_params": leaders[s],
            "follower_params": followers[s],
            "config": cfg,
        }
        for s in range(seeds)
    ]


def best_response_gains(game: Game, leader, follower, evaluate, run_phase, keys) -> list[dict]:
    """One extra phase of each side against the fixed final opponent, evaluated on the fixed
    rollouts, for the batch: ``leader`` / ``follower`` nets with a leading seed axis S, ``keys``
    [S, 2], ``evaluate`` / ``run_phase`` the batched ones of ``train_stackelberg_batch``.
    -> per seed {"leader": paired_gain of r_c, "follower": paired_gain of (19),
    "leader_under_new_follower": paired_gain of r_c when the follower best-responds,
    "follower_under_new_leader": likewise}."""
    k_l, k_f = _split_keys(jax.vmap(lambda k: jax.random.fold_in(k, 7))(keys), 2)
    base = evaluate(leader, follower)
    leader_br = run_phase("leader", k_l, leader, follower)["train_state"].params
    follower_br = run_phase("follower", k_f, leader, follower)["train_state"].params
    after_l = evaluate(leader_br, follower)
    after_f = evaluate(leader, follower_br)
    pairs = {
        "leader": (base["leader_reward"], after_l["leader_reward"]),
        "follower": (base["follower_reward"], after_f["follower_reward"]),
        "leader_under_new_follower": (base["leader_reward"], after_f["leader_reward"]),
        "follower_under_new_leader": (base["follower_reward"], after_l["follower_reward"]),
    }
    seeds = base["leader_reward"].shape[0]
    return [{k: paired_gain(b[s], a[s]) for k, (b, a) in pairs.items()} for s in range(seeds)]


def with_scheme(cfg: StackelbergConfig, scheme: str) -> StackelbergConfig:
    """``cfg`` under the jamming scheme ``scheme`` (a ScenarioConfig.jam_scheme value)."""
    return dataclasses.replace(cfg, scenario={**cfg.scenario, "jam_scheme": scheme})


__all__ = [
    "FOLLOWER_PPO",
    "LEADER_PPO",
    "Game",
    "PolicyAct",
    "StackelbergConfig",
    "batch_over_seeds",
    "best_response_gains",
    "make_game",
    "paired_gain",
    "policy_act",
    "seed_keys",
    "split_seeds",
    "train_stackelberg",
    "train_stackelberg_batch",
    "with_scheme",
]
