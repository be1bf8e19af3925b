"""Which head carries a policy's sampling noise (issue #21, item 5): the jamming schemes' trained
policies evaluated with one head at its mode at a time.

The held-out evaluation's greedy policy (every head at its mode) falls far below the sampled one
under the jamming schemes, and a first measurement put the fall on the association head: with
the association at its mode and every other head sampled, a fixed-jamming policy lost almost all
its reward. ``heads`` measures this on every seed. It takes the schemes experiment's trained
DT-RPPO policies (the same batch and cache as ``schemes``: when that ran under the same OUT, no
training is repeated) and evaluates each on the same held-out episodes (``claims.EVAL``) under
these action modes:

- ``sampled`` and ``greedy``: every head sampled, every head at its mode (the protocol's two);
- ``H greedy``: head H at its mode, every other head sampled, from the same draw as ``sampled``
  (``HeadwiseAct``), so "H greedy" - "sampled" isolates head H;
- ``H sampled``: head H sampled, every other head at its mode.

Next to the reward it reports what a schedule does to the data, per slot: collected from the
GUs, dropped at full GU queues, queued at the GUs (Mbit waiting), and throughput and
eavesdropping. The claims are paired over seeds: "H greedy" minus "sampled" reward for each
head a scheme uses (a diagnostic, in docs/RESULTS.md only, not the README's table).
"""

from __future__ import annotations

import pathlib
import time
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxdt import evaluation, provenance
from jaxdt.experiments import claims as claims_lib
from jaxdt.experiments import common, plots, schemes
from jaxdt.rl import ppo

NAME = "heads"
HEADS = ("assoc", "mode", "move", "next_hop")  # the action space's heads (envs.actions)
# the protocol's metrics, then what the schedule does to the GUs' data (info keys, per slot)
METRICS = (
    "reward", "secure_throughput", "throughput", "eavesdropped", "collected", "dropped", "queued",
)  # fmt: skip


@dataclass(frozen=True)
class HeadwiseAct:
    """``act((actor_params, greedy), obs, key, mask=None) -> env action``: each head h at its
    mode where ``greedy[h]`` (a bool [] per head), else sampled from the same draw as the
    all-sampled policy's (``rollout.PolicyAct``) with this key, so the modes are paired head by
    head. The choice is data, not a static flag: every mode of every run is one batch of one
    compiled program (``evaluate``)."""

    actor: Any
    head: Any

    def __call__(self, params, obs, key, mask=None):
        actor_params, greedy = params
        dist = self.actor.apply(actor_params, obs, mask)
        mode, draw = dist.mode(), dist.sample(seed=key)
        return self.head.to_action({k: jnp.where(greedy[k], mode[k], v) for k, v in draw.items()})


def modes() -> dict[str, frozenset]:
    """The action modes evaluated, each as the set of heads at their modes: sampled, greedy,
    and each head greedy alone or sampled alone."""
    out = {"sampled": frozenset(), "greedy": frozenset(HEADS)}
    for h in HEADS:
        out[f"{h} greedy"] = frozenset({h})
        out[f"{h} sampled"] = frozenset(HEADS) - {h}
    return out


def trained(base, seeds: int, cache_dir):
    """The schemes experiment's batch (``schemes.batch``, its cache shared). -> (actor params
    [R, ...], seeds [R], variants [R])."""
    res = schemes.batch(base, seeds, cache_dir)
    return res.policy["actor"], list(res.seeds), list(res.variants)


def evaluate_modes(
    env,
    params,
    policy,
    run_params,
    mode_params,
    seeds,
    variants,
    size,
    schemes_,
    join=None,
    metrics=METRICS,
) -> dict:
    """Every run [R] under every mode [M] on its held-out episodes: R x M runs of one program
    (run-major), each (run, mode) meeting the run's episodes. ``params``: the env params [R, ...];
    ``run_params`` [R, ...]: each row repeated M times; ``mode_params``: a dict of [M, ...] per
    mode, tiled R times; the policy's params are ``join(runs, modes)`` (default: the pair).
    -> {scheme: {mode: {metric: [S] per-seed means}}}, the seeds in batch order per scheme."""
    episodes, length = claims_lib.EVAL[size]
    names = list(mode_params)
    m_count, r_count = len(names), len(seeds)

    def repeat(tree):  # [R, ...] -> [R * M, ...], each run's row M times
        return jax.tree.map(lambda a: jnp.repeat(jnp.asarray(a), m_count, axis=0), tree)

    stacked = jax.tree.map(lambda *v: jnp.stack(v), *mode_params.values())  # [M, ...]
    tiled = jax.tree.map(lambda a: jnp.tile(a, (r_count,) + (1,) * (a.ndim - 1)), stacked)
    join = join or (lambda runs, modes: (runs, modes))
    keys = jnp.stack([evaluation.heldout_key(int(s)) for s in seeds])
    ev = evaluation.evaluate_batch(
        env,
        repeat(params),
        {"policy": policy},
        join(repeat(run_params), tiled),
        repeat(keys),
        episodes=episodes,
        episode_length=length,
        params_axis=0,
        metrics=metrics,
    )
    values = {
        k: np.asarray(ev["policy"][k]["values"], float).reshape(r_count, m_count) for k in metrics
    }
    out: dict = {}
    for s in schemes_:
        idx = [i for i, v in enumerate(variants) if v["jam_scheme"] == s]
        out[s] = {m: {k: values[k][idx, j].tolist() for k in metrics} for j, m in enumerate(names)}
    return out


def evaluate(base, actor, seeds, variants, size: str) -> dict:
    """Every run [R] under every mode of ``modes`` (``evaluate_modes``).
    -> {scheme: {mode: {metric: [S] per-seed means}}}, the seeds in batch order per scheme."""
    env, params = claims_lib.real_params(base, base.observation, seeds, variants)
    net, _, head = ppo.make_actor_critic(base.twin_learner(), env, env.default_params)
    greedy = {m: {h: jnp.asarray(h in g) for h in HEADS} for m, g in modes().items()}
    act = HeadwiseAct(net, head)
    return evaluate_modes(env, params, act, actor, greedy, seeds, variants, size, schemes.SCHEMES)


def head_claims(per: dict) -> list[dict]:
    """For each scheme and head: does putting that head alone at its mode lower the reward?
    ("H greedy" - "sampled", paired over seeds.) Fixed and no jamming ignore the mode head."""
    out = []
    for s in schemes.SCHEMES:
        for h in HEADS:
            if h == "mode" and s != "mode_switching":
                continue
            out.append(
                claims_lib.claim(
                    per[s][f"{h} greedy"]["reward"],
                    per[s]["sampled"]["reward"],
                    text=f"{h} at its mode (the rest sampled) lowers the reward ({s})",
                    paper="(diagnostic: not a claim of the paper)",
                    a=f"{h} greedy",
                    b="sampled",
                    metric=f"reward per slot ({s}, held-out)",
                    direction=-1,
                )
            )
    return out


def mode_figure(per: dict, names, seeds: int, path: pathlib.Path, arms) -> pathlib.Path:
    """Bars of held-out reward and of data queued at the GUs per action mode (``names``), one
    colour per scheme of ``arms``, from ``per[scheme][mode][metric]`` [S]."""
    fig, axes = plots.figure(2, figsize=(13, 4.5))
    x = np.arange(len(names))
    width = 0.8 / len(arms)
    for ax, metric in zip(axes, ("reward", "queued")):
        for j, s in enumerate(arms):
            cis = [claims_lib.ci(per[s][m][metric]) for m in names]
            mean = np.asarray([c["mean"] for c in cis], float)
            half = np.asarray([c["ci95"] or 0.0 for c in cis], float)
            ax.bar(
                x + (j - (len(arms) - 1) / 2) * width, mean, width, yerr=half, capsize=2,
                color=plots.COLORS[s], label=s,
            )  # fmt: skip
        ax.set_xticks(x, names, rotation=45, ha="right", fontsize=8)
        what = {"reward": "reward per slot", "queued": "Mbit queued at the GUs per slot"}[metric]
        ax.set(ylabel=f"held-out {what}", title=f"{what}, mean ± 95% CI (n={seeds})")
        ax.legend(fontsize=8)
    return plots.save(fig, path, dpi=120)


def run(
    name: str = NAME,
    out="runs",
    quick: bool = False,
    seeds: int | None = None,
    size: str | None = None,
) -> pathlib.Path:
    """Train (or load the schemes' cache), evaluate every mode, decide; write NAME.json/.png."""
    t_start = time.perf_counter()
    size = claims_lib.check_size(size or ("quick" if quick else "full"))
    seeds = seeds or (2 if size == "quick" else claims_lib.MIN_SEEDS)
    base = schemes.base_config(size=size)
    folder = common.experiment_dir(out, claims_lib.tag(name, "default", size), False)
    cache = pathlib.Path(out) / ".cache" / claims_lib.tag("schemes", "default", size)
    actor, seed_list, variants = trained(base, seeds, cache)
    t_eval = time.perf_counter()
    per = evaluate(base, actor, seed_list, variants, size)
    wall_eval = time.perf_counter() - t_eval
    names = list(modes())
    result: dict = {"experiment": claims_lib.tag(name, "default", size), "eval_metric": "reward"}
    result["modes"] = names
    result["methods"] = {
        s: {
            "eval": claims_lib.eval_entry({m: per[s][m]["reward"] for m in evaluation.MODES}),
            "per_mode": {
                m: {k: {**claims_lib.ci(v), "values": v} for k, v in per[s][m].items()}
                for m in names
            },
        }
        for s in schemes.SCHEMES
    }
    result["claims"] = head_claims(per)
    mode_figure(per, names, seeds, folder / f"{name}.png", schemes.SCHEMES)
    total = time.perf_counter() - t_start
    walls = {"train or load": t_eval - t_start, "eval": wall_eval}
    result["wall_s_by_part"] = walls
    result["wall_s_this_process"] = total
    config = {
        "size": size,
        "slam": base,
        "twin_learner": base.twin_learner(),
        "policies": "the schemes experiment's batch (its cache under OUT/.cache)",
        "evaluation": {
            "episodes": claims_lib.EVAL[size][0],
            "episode_length": claims_lib.EVAL[size][1] or base.scenario_config().episode_length,
            "key": "evaluation.heldout_key(seed)",
            "modes": names,
            "metrics": list(METRICS),
        },
        "worlds": "seed s runs in world_seed = s for every scheme",
    }
    result = provenance.stamp(result, config, seeds, total)
    common.save(folder, name, result)
    claims_lib.print_claims(result)
    return folder
