"""Fig. "DT improves the learning performance" (a), and the paper's claims about it, decided.

Four methods train on every seed s (seed s = world ``world_seed = s``, keys and initial policy):

- ``dt-ppo``, ``dt-rppo``: DT-SLAM, both in ONE batched program (methods x seeds), so a seed's
  two runs share their world, keys, initial policy and first deployment (paired);
- ``ideal-ppo``: PPO in the real env with ideal observations at the DT methods' real-interaction
  budget (``ideal_budget="interactions"``), the paper's x-axis;
- ``ideal-ppo-equal-compute``: the DT methods' own learner, env steps and gradient updates
  (``ideal_budget="compute"``: rounds x twin_timesteps real env steps), the fair "upper bound".

Ideal PPO's seeds are one vmapped program per budget. Every final number is a held-out
evaluation (``jaxdt.evaluation``): each policy in the real env of its seed's world for E episodes
from ``heldout_key(seed)``, greedy and sampled, the same episodes for every method at a seed (the
Ideal PPO policies see the ideal observation of the same world, the DT policies the partial one).
The learning curves stay training deployments and are labelled so. Claims are paired
differences over seeds (``stats.paired``), each with the seeds its effect would need.

A stopped run resumes: the DT batch checkpoints every round under ``OUT/.cache/<tag>`` (through
``common.slam_batch``) and each Ideal PPO batch, once trained and evaluated, is cached there as
JSON (``common.cached``).
"""

from __future__ import annotations

import csv
import dataclasses
import pathlib
import time

import numpy as np

from jaxdt import evaluation, provenance, runs, slam, stats
from jaxdt.experiments import claims as claims_lib
from jaxdt.experiments import common, metrics, plots

SIZES, EVAL, MIN_SEEDS = claims_lib.SIZES, claims_lib.EVAL, claims_lib.MIN_SEEDS
claim, worlds, tag = claims_lib.claim, claims_lib.worlds, claims_lib.tag
METHODS = ("dt-ppo", "dt-rppo", "ideal-ppo", "ideal-ppo-equal-compute")
COLORS = {**plots.COLORS, "ideal-ppo-equal-compute": "tab:olive"}


def base_config(
    quick: bool = False, preset: str = "default", size: str | None = None
) -> slam.SlamConfig:
    """The DT-SLAM run of each size. full: 10 rounds x 100 slots, 100k twin steps per round;
    medium: 5 rounds x 100 slots, 30k twin steps per round (what 16 seeds afford on 2 cores); quick:
    CI-sized, one round (a smaller learner too). ``size`` wins over ``quick``."""
    size = claims_lib.check_size(size or ("quick" if quick else "full"))
    if size == "quick":
        return slam.SlamConfig(
            rounds=1,
            deploy_slots=20,
            twin_timesteps=1600,
            gp_steps=5,
            grid_size=8,
            ppo={"num_envs": 16, "num_steps": 50, "num_minibatches": 2, "hidden_sizes": [32, 32]},
            preset=preset,
            log=False,
        )
    if size == "medium":
        return slam.SlamConfig(rounds=5, deploy_slots=100, twin_timesteps=30_000, preset=preset)
    return slam.SlamConfig(rounds=10, deploy_slots=100, twin_timesteps=100_000, preset=preset)


def evaluate(cfg: slam.SlamConfig, pcfg, observation: str, actor, seeds, size: str) -> dict:
    """``claims.evaluate``: the held-out evaluation of runs with per-run ``seeds``."""
    return claims_lib.evaluate(cfg, pcfg, observation, actor, seeds, size)


def _values(ev: dict) -> dict:
    return claims_lib.values(ev, "secure_throughput")


def ideal_config(cfg: slam.SlamConfig, budget: str) -> slam.SlamConfig:
    """Ideal PPO's run at ``budget``. "compute" trains exactly the DT learner's env steps and
    updates: rounds x the whole updates of one round's twin training (rounding the total once
    instead would give a round's remainders to Ideal PPO as extra updates)."""
    icfg = dataclasses.replace(cfg, method="ideal-ppo", ideal_budget=budget)
    if budget == "compute":
        icfg = dataclasses.replace(
            icfg, ideal_steps=cfg.rounds * cfg.twin_learner().total_timesteps
        )
    return icfg


def _ideal(cfg: slam.SlamConfig, seeds: int, budget: str, size: str, cache) -> dict:
    """Ideal PPO at ``budget`` for every seed (one vmapped program), trained and evaluated,
    cached as JSON: -> {"history": {"interactions" [U], "secure_throughput" [S][U]},
    "eval": {mode: [S]}, "summary": evaluation.summary, "wall_s", "env_steps"}."""
    icfg = ideal_config(cfg, budget)
    what = ("convergence-ideal", repr(icfg), seeds, budget, EVAL[size], "worlds=seed")

    def compute():
        t0 = time.perf_counter()
        res = slam.run(icfg, seeds, scenarios=worlds(range(cfg.seed, cfg.seed + seeds)))
        ev = evaluate(icfg, icfg.ideal_learner(), "ideal", res.policy["actor"], res.seeds, size)
        return {
            "history": {
                "interactions": np.asarray(res.history["interactions"]).tolist(),
                "secure_throughput": np.asarray(res.history["secure_throughput"]).tolist(),
            },
            "eval": _values(ev),
            "summary": evaluation.summary(ev),
            "wall_s": time.perf_counter() - t0,
            "env_steps": icfg.ideal_learner().total_timesteps,
        }

    return common.cached(cache, what, compute)


def claims(methods: dict) -> list[dict]:
    """The paper's convergence claims, each as a paired difference over seeds (greedy and
    sampled evaluation where the claim is about throughput)."""
    ev = {m: methods[m]["per_seed"] for m in methods}
    out = []
    for mode in evaluation.MODES:
        metric = f"secure_throughput ({mode}, held-out)"
        out.append(
            claim(
                ev["dt-rppo"][mode],
                ev["dt-ppo"][mode],
                text=f"RPPO +8.6% secure throughput ({mode})",
                paper="+8.6% (DT-RPPO over DT-PPO)",
                a="dt-rppo",
                b="dt-ppo",
                metric=metric,
                direction=+1,
                paper_fraction=0.086,
            )
        )
    tr = {
        m: methods[m]["training"]["interactions_to_95pct"]["values"] for m in ("dt-rppo", "dt-ppo")
    }
    out.append(
        claim(
            tr["dt-rppo"],
            tr["dt-ppo"],
            text="RPPO converges with 12% fewer real interactions",
            paper="12% fewer interactions (DT-RPPO vs DT-PPO)",
            a="dt-rppo",
            b="dt-ppo",
            metric="interactions to 95% of final (training deployments)",
            direction=-1,
            paper_fraction=-0.12,
        )
    )
    for mode in evaluation.MODES:
        metric = f"secure_throughput ({mode}, held-out)"
        out.append(
            claim(
                ev["dt-rppo"][mode],
                ev["ideal-ppo"][mode],
                text=f"DT-RPPO above Ideal PPO at equal real interactions ({mode})",
                paper="DT better than Ideal PPO at the same real interactions",
                a="dt-rppo",
                b="ideal-ppo",
                metric=metric,
                direction=+1,
            )
        )
    for mode in evaluation.MODES:
        metric = f"secure_throughput ({mode}, held-out)"
        out.append(
            claim(
                ev["ideal-ppo-equal-compute"][mode],
                ev["dt-rppo"][mode],
                text=f"Ideal PPO (equal compute) is the upper bound ({mode})",
                paper="Ideal PPO is the upper bound",
                a="ideal-ppo-equal-compute",
                b="dt-rppo",
                metric=metric,
                direction=+1,
            )
        )
    return out


def _training(histories: list[dict]) -> dict:
    """The training-deployment summary of a method's runs (``metrics.summary`` per seed)."""
    s = [metrics.summary(h) for h in histories]
    return {
        "label": "training deployments (not held-out)",
        "final_secure_throughput": {
            **claims_lib.mean_ci_n([x["final_secure_throughput"] for x in s]),
            "values": [x["final_secure_throughput"] for x in s],
        },
        "interactions_to_95pct": {
            **claims_lib.mean_ci_n([x["interactions_to_95pct"] for x in s]),
            "values": [x["interactions_to_95pct"] for x in s],
        },
        "real_interactions": int(histories[0]["interactions"][-1]),
    }


def train_methods(base: slam.SlamConfig, seeds: int, size: str, cache) -> tuple[dict, dict, dict]:
    """Every method of ``METHODS`` at ``base`` on every seed (seed s in world s): DT-PPO and
    DT-RPPO in one batched program checkpointed every round under ``cache``, Ideal PPO at both
    budgets one vmapped program each (cached as JSON), each final policy evaluated held out.
    The convergence experiment runs it once, ``num-gus`` once per number of GUs.

    -> (methods {method: {"eval", "per_seed", "training", "env_steps"}}, histories {method:
    [per seed]}, wall times {part: s})."""
    seed_list = list(range(base.seed, base.seed + seeds))
    # DT-PPO and DT-RPPO, every seed, in one batched program, checkpointed every round
    dt = common.slam_batch(
        base, seeds, slam.DT_METHODS, scenarios=worlds(seed_list), cache_dir=cache
    )
    t_eval = time.perf_counter()
    dt_eval = evaluate(
        base, base.twin_learner(), base.observation, dt.policy["actor"], dt.seeds, size
    )
    dt_eval_s = time.perf_counter() - t_eval
    vals = _values(dt_eval)
    methods, histories = {}, {}
    for m in ("dt-ppo", "dt-rppo"):
        idx = [i for i, x in enumerate(dt.methods) if x == m]
        histories[m] = [dt[i].history for i in idx]
        per = {mode: [vals[mode][i] for i in idx] for mode in vals}
        summ = claims_lib.eval_entry(per)
        methods[m] = {
            "eval": summ,
            "per_seed": {"seeds": [dt.seeds[i] for i in idx], **per},
            "training": _training(histories[m]),
            "env_steps": base.rounds * base.twin_learner().total_timesteps,
        }
    walls = {"dt-slam": float(sum(np.sum(v) for v in dt.timings.values())), "dt-eval": dt_eval_s}
    for m, budget in (("ideal-ppo", "interactions"), ("ideal-ppo-equal-compute", "compute")):
        res = _ideal(base, seeds, budget, size, cache)
        hist = res["history"]
        histories[m] = [
            {"interactions": hist["interactions"], "secure_throughput": y}
            for y in hist["secure_throughput"]
        ]
        methods[m] = {
            "eval": res["summary"],
            "per_seed": {"seeds": seed_list, **res["eval"]},
            "training": _training(histories[m]),
            "env_steps": res["env_steps"],
            "ideal_budget": budget,
        }
        walls[m] = float(res["wall_s"])
    return methods, histories, walls


def run(
    name: str = "convergence",
    out="runs",
    quick: bool = False,
    seeds: int | None = None,
    preset: str = "default",
    size: str | None = None,
    association: str = "per_gu",
) -> pathlib.Path:
    """Train, evaluate and decide; -> the folder with convergence.json (summary and claims),
    curves.json (per-seed training histories), convergence.csv and convergence.png.
    ``association``: ``ScenarioConfig.association`` of every method, Ideal PPO's included (the
    paper's per-GU head by default; ``"max_weight"`` asks what the claims become when a rule
    schedules, docs/MODEL.md [I-26])."""
    t_start = time.perf_counter()
    size = size or ("quick" if quick else "full")
    seeds = seeds or (2 if size == "quick" else MIN_SEEDS)
    base = claims_lib.with_association(base_config(size=size, preset=preset), association)
    name_tag = tag(name, preset, size, association)
    folder = runs.new_run_dir(out, name_tag)
    cache = pathlib.Path(out) / ".cache" / name_tag
    methods, histories, walls = train_methods(base, seeds, size, cache)
    episodes, length = EVAL[size]
    config = {
        "size": size,
        "preset": preset,
        "association": association,
        "slam": base,
        "twin_learner": base.twin_learner(),
        "ideal_learner": {b: ideal_config(base, b).ideal_learner() for b in slam.IDEAL_BUDGETS},
        "evaluation": {
            "episodes": episodes,
            "episode_length": length or base.scenario_config().episode_length,
            "key": "evaluation.heldout_key(seed)",
            "env": "the real env of the seed's world",
        },
        "worlds": "seed s runs in world_seed = s for every method",
        "real_interactions": base.real_interactions,
    }
    result = {
        "experiment": name_tag.removesuffix("-quick"),
        "eval_metric": "secure_throughput",
        "methods": methods,
        "claims": claims(methods),
        "wall_s_by_part": walls,
    }
    # the run's cost: every part's own compute (restored from the cache on a resume) plus this
    # process's remainder; wall_s_this_process is the time this invocation took
    total = time.perf_counter() - t_start
    result["wall_s_this_process"] = total
    wall = sum(walls.values()) + max(0.0, total - sum(walls.values()))
    result = provenance.stamp(result, config, seeds, wall)
    common.save(folder, "convergence", result)
    _curves(folder, base, histories, methods)
    claims_lib.print_claims(result)
    return folder


def _curves(folder: pathlib.Path, base: slam.SlamConfig, histories: dict, methods: dict) -> None:
    """curves.json, convergence.csv and convergence.png: the training-deployment curves on a
    common interaction grid (mean and 95% CI over seeds), and the equal-compute Ideal PPO run
    against the DT methods' held-out finals."""
    budget = base.real_interactions
    short = ("dt-ppo", "dt-rppo", "ideal-ppo")
    grid = np.linspace(0, max(histories[m][0]["interactions"][-1] for m in short), 50)
    curves = {}
    for m in short:
        ys = np.stack(
            [np.interp(grid, h["interactions"], h["secure_throughput"]) for h in histories[m]]
        )
        mean, half = stats.mean_ci(ys)
        curves[m] = {"mean": mean, "ci95": half}
    runs.write_json(
        folder / "curves.json",
        {"label": "training deployments", "grid": grid, "curves": curves, "histories": histories},
    )
    with open(folder / "convergence.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["interactions"] + [f"{m}_{k}" for m in curves for k in ("mean", "ci95")])
        for i, x in enumerate(grid):
            w.writerow([x] + [curves[m][k][i] for m in curves for k in ("mean", "ci95")])
    fig, axes = plots.figure(2, figsize=(13, 4))
    ax, ax2 = axes
    for m, c in curves.items():
        plots.band(ax, grid, c["mean"], c["ci95"], f"{m} (n={len(histories[m])})", COLORS[m])
    ax.set(
        xlabel="real interactions (UAV reports)",
        ylabel="secure throughput (Mbit/slot)",
        title="Training deployments: Ideal PPO vs DT-PPO vs DT-RPPO",
    )
    ax.legend()
    long = histories["ideal-ppo-equal-compute"]
    x_long = np.asarray(long[0]["interactions"], float)
    window = max(3, len(x_long) // 50)
    y_long = np.stack([metrics.trailing_mean(h["secure_throughput"], window) for h in long])
    mean, half = stats.mean_ci(y_long)
    plots.band(
        ax2,
        x_long,
        mean,
        half,
        f"ideal-ppo, equal compute: training (n={len(long)})",
        COLORS["ideal-ppo-equal-compute"],
    )
    for m in ("dt-rppo", "dt-ppo"):
        ev = methods[m]["eval"]["sampled"]["mean"]
        ax2.axhline(
            ev,
            color=COLORS[m],
            ls="--",
            label=f"{m}: held-out sampled, after {budget} interactions",
        )
    ax2.axvline(budget, color="k", lw=0.8)
    ax2.set(
        xscale="log",
        xlabel="real interactions (log)",
        ylabel="secure throughput (Mbit/slot)",
        title="Ideal PPO with the DT learner's compute",
    )
    ax2.legend(fontsize=8)
    fig.tight_layout()
    plots.save(fig, folder / "convergence.png", dpi=120)
