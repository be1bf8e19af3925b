"""Is a good deterministic policy within the observation's reach? (issue #21, item 5): the
schedule-and-age head's trained policies evaluated with a max-weight schedule in place of the
association head.

The greedy policy (every head at its mode) of the jamming schemes collapses: its schedule
serves the same GUs every slot while their data waits elsewhere (``association``). With the
service age in the observation (``observation = "served"``, [I-25]) a deterministic schedule
that serves every GU in turn is a function of what the policy observes, and still the trained
policy's mode does not schedule. Two readings remain: PPO does not find such a mode because it
optimises the sampled policy (a learner limit), or no deterministic schedule does well here
(a property of the model). ``max-weight`` tells them apart with the classic scheduler of
wireless networks, computed from the observation alone (``max_weight_schedule``): each serving
LE-UAV takes, one pair at a time, the GU of largest weight w_qz = (age_q + 1e-3) r_qz, where
age_q is the GU's slots since it was last served over T (what the policy observes; the data
waiting at a GU grows with it) and r_qz the G2U rate of its last measurement; each GU goes to
at most one UAV, and a jamming UAV takes none. Every other head is the trained policy's.

It takes the association experiment's trained batch of that head (DT-RPPO under mode switching
and fixed jamming, the same cache: when ``association`` ran under the same OUT and code, no
training is repeated) and evaluates each policy on the protocol's held-out episodes under four
action modes, every (run, mode) pair one batch of one compiled program:

- ``sampled`` and ``greedy``: the protocol's two;
- ``max-weight, rest greedy``: the rule's schedule, every other head at its mode (a
  deterministic policy);
- ``max-weight, rest sampled``: the rule's schedule, every other head sampled (the same draws).

The claims (paired over seeds, per scheme; a diagnostic, in docs/RESULTS.md only): the
deterministic policy against the sampled one and against the greedy one, the rule's schedule
against the sampled schedule, and mode switching against fixed jamming under the deterministic
policy.
"""

from __future__ import annotations

import dataclasses
import pathlib
import time
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxdt import evaluation
from jaxdt.envs import actions
from jaxdt.experiments import association, heads, schemes
from jaxdt.experiments import claims as claims_lib
from jaxdt.rl import ppo

NAME = "max-weight"
HEAD = "served"  # the association study's head whose observation holds the service age
PAIR = association.PAIR
METRICS = association.METRICS
AGE_FLOOR = 1e-3  # orders GUs served in the last slot (age 0) by rate, below every waiting GU
# each mode: (the association from the rule, every other head at its mode)
MODES = {
    "sampled": (False, False),
    "greedy": (False, True),
    "max-weight, rest greedy": (True, True),
    "max-weight, rest sampled": (True, False),
}


def max_weight_schedule(rate: jax.Array, age: jax.Array, serving: jax.Array) -> jax.Array:
    """rate [Q, Z] (G2U rates, 0 for padded GUs and UAVs; any positive scale), age [Q] (slots
    since served, any positive scale), serving [Z] 0/1 -> schedule [Z] int (0 idle, k = GU k-1).

    Greedy max-weight matching: Z times, the (GU, serving UAV) pair of largest weight
    (age + AGE_FLOOR) * rate among the GUs and UAVs not yet matched is matched; a UAV whose best
    weight is 0 (no reachable GU) idles. Z is a handful, so the Z picks are a scan."""
    q_count, z_count = rate.shape
    w = (age[:, None] + AGE_FLOOR) * rate * serving[None, :]

    def pick(carry, _):
        w, schedule = carry
        q, z = jnp.unravel_index(jnp.argmax(w), w.shape)
        ok = w[q, z] > 0.0
        schedule = jnp.where(ok, schedule.at[z].set(q + 1), schedule)
        taken = (jnp.arange(q_count)[:, None] == q) | (jnp.arange(z_count)[None, :] == z)
        return (jnp.where(ok & taken, 0.0, w), schedule), None

    (_, schedule), _ = jax.lax.scan(
        pick, (w, jnp.zeros((z_count,), jnp.int32)), None, length=z_count
    )
    return schedule


def observed(obs: jax.Array, num_gus: int, num_uavs: int) -> tuple[jax.Array, jax.Array]:
    """The served observation's G2U rates [Q, Z] and service ages [Q] (both normalised), by its
    layout in ``SecureUAV.get_obs``: L (UAV positions 2Z, EA position 2), the buffers D (Z), R
    (Q Z), S (Z (Z + 1)), t / T (1), then the ages (Q)."""
    q, z = num_gus, num_uavs
    start = 2 * z + 2 + z
    rate = obs[start : start + q * z].reshape(q, z)
    return rate, obs[obs.shape[-1] - q :]


def obs_size(num_gus: int, num_uavs: int) -> int:
    """The served observation's length under that layout (checked against the env's)."""
    q, z = num_gus, num_uavs
    return 2 * z + 2 + z + q * z + z * (z + 1) + 1 + q


class Scheme(NamedTuple):
    """What ``actions.jamming_modes`` reads of the params: jam_scheme [], fixed_jammer []."""

    jam_scheme: jax.Array
    fixed_jammer: jax.Array


@dataclasses.dataclass(frozen=True)
class MaxWeightAct:
    """``act((actor_params, rule, greedy, scheme, uav_mask), obs, key, mask=None) -> action``:
    the actor's heads at their modes where ``greedy`` (bool []), else drawn with this key (the
    draw the protocol's sampled policy makes); where ``rule`` (bool []) the schedule is
    ``max_weight_schedule`` of the observation, with the UAVs that the chosen modes leave
    serving under ``scheme`` (``Scheme``) and ``uav_mask`` [Z]. The choices are data, so every
    mode of every run is one batch of one program."""

    actor: Any
    head: Any
    num_gus: int
    num_uavs: int

    def __call__(self, params, obs, key, mask=None):
        actor_params, rule, greedy, scheme, uav_mask = params
        dist = self.actor.apply(actor_params, obs, mask)
        raw = jax.tree.map(lambda m, d: jnp.where(greedy, m, d), dist.mode(), dist.sample(seed=key))
        action = self.head.to_action(raw)
        serving = (1.0 - actions.jamming_modes(action["mode"], scheme) * uav_mask) * uav_mask
        rate, age = observed(obs, self.num_gus, self.num_uavs)
        ruled = max_weight_schedule(rate, age, serving).astype(action["schedule"].dtype)
        return {**action, "schedule": jnp.where(rule, ruled, action["schedule"])}


def trained(base, seeds: int, cache_dir):
    """The association experiment's batch of ``HEAD`` (MS and FJ x seeds, its cache shared).
    -> (actor params [R, ...], seeds [R], variants [R])."""
    res = schemes.batch(association.head_config(base, HEAD), seeds, cache_dir, schemes=PAIR)
    return res.policy["actor"], list(res.seeds), list(res.variants)


def evaluate(cfg, actor, seeds, variants, size: str) -> dict:
    """Every run [R] under every mode of ``MODES`` on its held-out episodes (run-major, R x M
    runs of one program). cfg: the head's SlamConfig.
    -> {scheme: {mode: {metric: [S] per-seed means}}}, seeds in batch order per scheme."""
    episodes, length = claims_lib.EVAL[size]
    m_count, r_count = len(MODES), len(seeds)
    scen = cfg.scenario_config()
    env, params = claims_lib.real_params(cfg, cfg.observation, seeds, variants)
    want = env.observation_space(env.default_params).shape[-1]
    if obs_size(scen.num_gus, scen.num_uavs) != want:
        raise ValueError(f"max-weight reads the served observation's layout; got size {want}")
    net, _, head = ppo.make_actor_critic(cfg.twin_learner(), env, env.default_params)

    def repeat(tree):  # [R, ...] -> [R * M, ...], each run's row M times
        return jax.tree.map(lambda a: jnp.repeat(jnp.asarray(a), m_count, axis=0), tree)

    rule = jnp.tile(jnp.asarray([r for r, _ in MODES.values()]), r_count)
    greedy = jnp.tile(jnp.asarray([g for _, g in MODES.values()]), r_count)
    scheme = Scheme(params.jam_scheme, params.fixed_jammer)
    keys = jnp.stack([evaluation.heldout_key(int(s)) for s in seeds])
    ev = evaluation.evaluate_batch(
        env,
        repeat(params),
        {"policy": MaxWeightAct(net, head, scen.num_gus, scen.num_uavs)},
        (repeat(actor), rule, greedy, repeat(scheme), repeat(params.uav_mask)),
        repeat(keys),
        episodes=episodes,
        episode_length=length,
        params_axis=0,
        metrics=METRICS,
    )
    values = {
        k: np.asarray(ev["policy"][k]["values"], float).reshape(r_count, m_count) for k in METRICS
    }
    out: dict = {}
    for s in PAIR:
        idx = [i for i, v in enumerate(variants) if v["jam_scheme"] == s]
        out[s] = {m: {k: values[k][idx, j].tolist() for k in METRICS} for j, m in enumerate(MODES)}
    return out


def claims(per: dict) -> list[dict]:
    """Per scheme: the deterministic policy (the rule's schedule, the rest at their modes)
    against the sampled and the greedy policy, the rule's schedule against the sampled one
    (the rest sampled); then MS against FJ under the deterministic policy."""
    why = "(not in the paper: is a good deterministic policy in the observation's reach?)"
    rows = (
        ("max-weight, rest greedy", "sampled", "a deterministic policy at the sampled one's level"),
        ("max-weight, rest greedy", "greedy", "the max-weight schedule mends the greedy policy"),
        ("max-weight, rest sampled", "sampled", "max-weight above the sampled schedule"),
    )
    out = []
    for s in PAIR:
        for a, b, text in rows:
            out.append(
                claims_lib.claim(
                    per[s][a]["reward"],
                    per[s][b]["reward"],
                    text=f"{text} ({s})",
                    paper=why,
                    a=a,
                    b=b,
                    metric=f"reward per slot ({s}, held-out)",
                    direction=1,
                )
            )
    ms, fj = PAIR
    det = "max-weight, rest greedy"
    out.append(
        claims_lib.claim(
            per[ms][det]["reward"],
            per[fj][det]["reward"],
            text="mode switching above fixed jamming (max-weight, rest greedy)",
            paper="mode switching best",
            a=ms,
            b=fj,
            metric=f"reward per slot ({det}, held-out)",
            direction=1,
        )
    )
    return out


def run(
    name: str = NAME,
    out="runs",
    quick: bool = False,
    seeds: int | None = None,
    size: str | None = None,
) -> pathlib.Path:
    """Train (or load the association study's cache), evaluate every mode, decide; write
    NAME.json and NAME.png."""
    run_ = claims_lib.start(
        name, out, quick, seeds, size, claims_lib.MIN_SEEDS // 2, cache_name=association.NAME
    )
    base = schemes.base_config(size=run_.size)
    cfg = association.head_config(base, HEAD)
    t_train = time.perf_counter()
    actor, seed_list, variants = trained(base, run_.seeds, run_.cache)
    t_eval = time.perf_counter()
    per = evaluate(cfg, actor, seed_list, variants, run_.size)
    wall_eval = time.perf_counter() - t_eval
    names = list(MODES)
    result: dict = {"experiment": run_.tag, "eval_metric": "reward", "modes": names}
    result["methods"] = {
        s: {
            "eval": claims_lib.eval_entry({m: per[s][m]["reward"] for m in evaluation.MODES}),
            "per_mode": {
                m: {k: {**claims_lib.ci(v), "values": v} for k, v in per[s][m].items()}
                for m in names
            },
        }
        for s in PAIR
    }
    result["claims"] = claims(per)
    heads.mode_figure(per, names, run_.seeds, run_.folder / f"{name}.png", PAIR)
    config = {
        "size": run_.size,
        "slam": cfg,
        "twin_learner": cfg.twin_learner(),
        "policies": f"the association experiment's {HEAD!r} batch (its cache under OUT/.cache)",
        "rule": "max_weight_schedule: greedy matching by (age + 1e-3) * rate, serving UAVs only",
        "evaluation": {**claims_lib.eval_config(run_.size, cfg), "modes": names},
        "worlds": "seed s runs in world_seed = s for every scheme",
    }
    walls = {"train or load": t_eval - t_train, "eval": wall_eval}
    return claims_lib.finish(run_, result, config, walls)


__all__ = ["MODES", "MaxWeightAct", "NAME", "max_weight_schedule", "observed", "run"]
