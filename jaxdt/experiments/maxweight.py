"""Is a good deterministic policy within reach, and does a learner get there with it? (issue
#21, item 5): a max-weight schedule in place of the learned association, in evaluation and in
training.

The greedy policy (every head at its mode) of the jamming schemes collapses: its schedule
serves the same GUs every slot while their data waits elsewhere (``association``). With the
service age in the observation (``observation = "served"``, [I-25]) a deterministic schedule
that serves every GU in turn is a function of what the policy observes, and still the trained
policy's mode does not schedule. Two readings remain: PPO does not find such a mode because it
optimises the sampled policy (a learner limit), or no deterministic schedule does well here (a
property of the model). ``max-weight`` tells them apart with the classic scheduler of wireless
networks (``actions.max_weight_schedule``): each serving LE-UAV takes, one pair at a time, the
GU of largest weight (age_q + 1e-3) r_qz, where age_q is the GU's slots since it was last
served over T (the data waiting at a GU grows with it) and r_qz the G2U rate of its last
measurement; each GU goes to at most one UAV, and a jamming UAV takes none [I-26].

Three trained batches, DT-RPPO under mode switching and fixed jamming on the same seeds,
worlds and keys:

- ``per_gu`` and ``served``: the association experiment's per-GU head (the default) and
  schedule-and-age head (its cache: when ``association`` ran under the same OUT and code, they
  are not trained again);
- ``max_weight``: ``ScenarioConfig.association = "max_weight"``, the paper's observation, no
  association head: the env schedules by max-weight in every slot of the twin and of the real
  env, and PPO learns the movement, jamming and relay heads around it.

Every final policy is evaluated on the protocol's held-out episodes. The ``served`` policies
are evaluated under four action modes (every (run, mode) pair one batch of one program): the
protocol's ``sampled`` and ``greedy``; ``max-weight, rest greedy``, the rule's schedule from the
observation with every other head at its mode (a deterministic policy); and ``max-weight, rest
sampled``, the rule's schedule with the other heads sampled from the same draws.

The claims (paired over seeds, per scheme; a diagnostic, in docs/RESULTS.md only): the
deterministic ``served`` policy against its sampled and greedy ones, the rule's schedule
against the sampled schedule; the ``max_weight`` learner against the per-GU head (greedy and
sampled) and its greedy policy against the best sampled one (``served``); mode switching
against fixed jamming under both deterministic policies.
"""

from __future__ import annotations

import dataclasses
import pathlib
import time
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxdt import evaluation
from jaxdt.envs import actions
from jaxdt.experiments import association, heads, schemes
from jaxdt.experiments import claims as claims_lib
from jaxdt.rl import ppo

NAME = "max-weight"
HEAD = "served"  # the association study's head whose observation holds the service age
# the trained batches: two of the association study's heads, and the learner around the rule
ARMS = ("per_gu", HEAD, "max_weight")
ARM_TEXT = {"per_gu": "per-GU head", HEAD: "schedule + age", "max_weight": "max-weight, trained"}
PAIR = association.PAIR
METRICS = association.METRICS
# each mode: (the association from the rule, every other head at its mode)
MODES = {
    "sampled": (False, False),
    "greedy": (False, True),
    "max-weight, rest greedy": (True, True),
    "max-weight, rest sampled": (True, False),
}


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
        ruled = actions.max_weight_schedule(rate, age, serving).astype(action["schedule"].dtype)
        return {**action, "schedule": jnp.where(rule, ruled, action["schedule"])}


def trained(base, seeds: int, cache_dir):
    """The association experiment's batch of ``HEAD`` (MS and FJ x seeds, its cache shared).
    -> (actor params [R, ...], seeds [R], variants [R])."""
    res = schemes.batch(association.head_config(base, HEAD), seeds, cache_dir, schemes=PAIR)
    return res.policy["actor"], list(res.seeds), list(res.variants)


def arm_config(base, arm: str):
    """The size's DT-RPPO run of arm ``arm`` (``ARMS``)."""
    if arm in association.HEADS:
        return association.head_config(base, arm)
    return claims_lib.with_association(base, "max_weight")


def evaluate(cfg, actor, seeds, variants, size: str) -> dict:
    """Every run [R] under every mode of ``MODES`` on its held-out episodes (run-major, R x M
    runs of one program). cfg: the head's SlamConfig.
    -> {scheme: {mode: {metric: [S] per-seed means}}}, seeds in batch order per scheme."""
    scen = cfg.scenario_config()
    env, params = claims_lib.real_params(cfg, cfg.observation, seeds, variants)
    want = env.observation_space(env.default_params).shape[-1]
    if obs_size(scen.num_gus, scen.num_uavs) != want:
        raise ValueError(f"max-weight reads the served observation's layout; got size {want}")
    net, _, head = ppo.make_actor_critic(cfg.twin_learner(), env, env.default_params)
    runs = (actor, Scheme(params.jam_scheme, params.fixed_jammer), params.uav_mask)
    choices = {m: (jnp.asarray(r), jnp.asarray(g)) for m, (r, g) in MODES.items()}

    def join(run, mode):  # -> MaxWeightAct's (actor, rule, greedy, scheme, uav_mask)
        return (run[0], mode[0], mode[1], run[1], run[2])

    act = MaxWeightAct(net, head, scen.num_gus, scen.num_uavs)
    return heads.evaluate_modes(
        env, params, act, runs, choices, seeds, variants, size, PAIR, join, METRICS
    )


def label(scheme: str, arm: str) -> str:
    """The result's method key: ``"mode_switching@max_weight"``."""
    return f"{scheme}@{arm}"


def claims(per: dict) -> list[dict]:
    """``per[label][mode]["reward"]`` [S] -> the claims of the module's docstring."""
    why = "(not in the paper: is a good deterministic policy in reach? issue #21 item 5)"
    det = "max-weight, rest greedy"
    rows = []  # (a label, a mode, b label, b mode, text)
    for s in PAIR:
        sv, pg, mw = label(s, HEAD), label(s, "per_gu"), label(s, "max_weight")
        rows += [
            (sv, det, sv, "sampled", "schedule + age: max-weight, rest greedy above sampled"),
            (sv, det, sv, "greedy", "schedule + age: max-weight mends the greedy policy"),
            (sv, "max-weight, rest sampled", sv, "sampled", "max-weight above sampled schedule"),
            (mw, "greedy", pg, "greedy", "max-weight, trained: above the per-GU head"),
            (mw, "sampled", pg, "sampled", "max-weight, trained: above the per-GU head"),
            (mw, "greedy", sv, "sampled", "max-weight, trained: greedy above the best sampled"),
        ]
    out = []
    for a, a_mode, b, b_mode, text in rows:
        scheme = a.split("@")[0]
        mode = f" ({a_mode})" if a_mode == b_mode else ""
        out.append(
            claims_lib.claim(
                per[a][a_mode]["reward"],
                per[b][b_mode]["reward"],
                text=f"{text} ({scheme}){mode}",
                paper=why,
                a=f"{a} {a_mode}",
                b=f"{b} {b_mode}",
                metric="reward per slot (held-out)",
                direction=1,
            )
        )
    ms, fj = PAIR
    for arm, mode in ((HEAD, det), ("max_weight", "greedy")):
        out.append(
            claims_lib.claim(
                per[label(ms, arm)][mode]["reward"],
                per[label(fj, arm)][mode]["reward"],
                text=f"mode switching above fixed jamming ({ARM_TEXT[arm]}, {mode})",
                paper="mode switching best",
                a=label(ms, arm),
                b=label(fj, arm),
                metric=f"reward per slot ({mode}, held-out)",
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
    """Train (or load the association study's and this study's caches) every arm, evaluate,
    decide; write NAME.json and NAME.png."""
    run_ = claims_lib.start(
        name, out, quick, seeds, size, claims_lib.MIN_SEEDS // 2, cache_name=association.NAME
    )
    own_cache = pathlib.Path(out) / ".cache" / claims_lib.tag(name, "default", run_.size)
    base = schemes.base_config(size=run_.size)
    per: dict = {}
    jamming: dict = {}  # who jams, per UAV (the two trained arms' deployments; schemes.py)
    walls: dict = {}
    for arm in ("per_gu", "max_weight"):
        cache = run_.cache if arm in association.HEADS else own_cache
        res = schemes.train_and_evaluate(
            arm_config(base, arm), run_.seeds, run_.size, cache, schemes=PAIR, metrics=METRICS
        )
        for s in PAIR:
            per[label(s, arm)] = {
                mode: {k: res["eval"][s][k][mode] for k in METRICS} for mode in evaluation.MODES
            }
            jamming[label(s, arm)] = schemes.jamming_summary(res["jamming"][s])
        walls.update({f"{arm}/{k}": v for k, v in res["wall_s"].items()})
    t_train = time.perf_counter()
    actor, seed_list, variants = trained(base, run_.seeds, run_.cache)
    t_eval = time.perf_counter()
    served = evaluate(arm_config(base, HEAD), actor, seed_list, variants, run_.size)
    walls.update({f"{HEAD}/train or load": t_eval - t_train})
    walls[f"{HEAD}/eval"] = time.perf_counter() - t_eval
    for s in PAIR:
        per[label(s, HEAD)] = served[s]
    order = [label(s, a) for s in PAIR for a in ARMS]
    names = list(MODES)
    result: dict = {"experiment": run_.tag, "eval_metric": "reward", "modes": names}
    result["methods"] = {
        lab: {
            "eval": claims_lib.eval_entry({m: per[lab][m]["reward"] for m in evaluation.MODES}),
            "per_mode": {
                m: {k: {**claims_lib.ci(v), "values": v} for k, v in per[lab][m].items()}
                for m in names
                if m in per[lab]
            },
            **({"jamming_per_uav": jamming[lab]} if lab in jamming else {}),
        }
        for lab in order
    }
    result["claims"] = claims(per)
    figure(per, run_.seeds, run_.folder / f"{name}.png")
    config = {
        "size": run_.size,
        "arms": {a: arm_config(base, a).scenario for a in ARMS},
        "slam": base,
        "twin_learner": base.twin_learner(),
        "policies": "per_gu and served: the association experiment's batches (its cache)",
        "rule": "actions.max_weight_schedule: greedy matching by (age + 1e-3) * rate",
        "evaluation": {**claims_lib.eval_config(run_.size, base), "modes": names},
        "worlds": "seed s runs in world_seed = s for every scheme and arm",
    }
    return claims_lib.finish(run_, result, config, walls)


def figure(per: dict, seeds: int, path: pathlib.Path) -> pathlib.Path:
    """Held-out reward and data queued at the GUs: per scheme, the per-GU head, the schedule +
    age head (sampled, greedy, max-weight with the rest greedy) and the max-weight learner."""
    bars = [
        ("per_gu", "sampled"), ("per_gu", "greedy"), (HEAD, "sampled"), (HEAD, "greedy"),
        (HEAD, "max-weight, rest greedy"), ("max_weight", "sampled"), ("max_weight", "greedy"),
    ]  # fmt: skip
    names = [f"{ARM_TEXT[a]}: {m}" for a, m in bars]
    table = {
        s: {n: per[label(s, a)][m] for n, (a, m) in zip(names, bars, strict=True)} for s in PAIR
    }
    return heads.mode_figure(table, names, seeds, path, PAIR)


__all__ = [
    "ARMS",
    "MODES",
    "MaxWeightAct",
    "NAME",
    "arm_config",
    "claims",
    "label",
    "observed",
    "run",
]
