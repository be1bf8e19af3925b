"""Fig. "DT improves the learning performance" (b): the multi-stage Stackelberg training process.

The LE-UAVs and the EA-UAV learn in alternating PPO phases (``jaxdt.rl.stackelberg``) in the
real environment. Per jamming scheme, over seeds run as one batch (``train_stackelberg_batch``;
seed s is the single run with PRNGKey(s)): both sides' per-slot rewards per PPO update vs
training steps (mean and 95% CI, phase boundaries marked), their evaluations after every phase,
and the equilibrium diagnostic (what ONE more best-response phase of each side against the final
opponent gains). The paper shows DT-RPPO / DT-PPO / Ideal PPO leaders in this
figure; here the leader learns with PPO in the real env (the alternation itself is the subject).

JSON/CSV hold the raw per-update curves; the PNG averages them over one episode's worth of
updates within each phase (``episode_smooth``). Phase seconds include compilation the first time;
``train_seconds_per_seed`` is the batch's training time divided by its seeds (amortised).
"""

from __future__ import annotations

import csv
import dataclasses
import pathlib
import time

import numpy as np

from jaxdt import provenance
from jaxdt import runs as runs_io
from jaxdt.experiments import common, plots
from jaxdt.rl import stackelberg as sg

QUICK_PPO = {
    "num_envs": 16,
    "num_steps": 20,
    "num_minibatches": 2,
    "num_epochs": 2,
    "hidden_sizes": (32, 32),
}


SIZES = ("quick", "full", "long")


def base_config(quick: bool = False, size: str | None = None) -> sg.StackelbergConfig:
    """full: the paper's scenario (30 GUs, 3 LE-UAVs, T = 100), 5 phases per side of 64k / 32k
    env steps (leaders / EA-UAV), 480k in all; long: 12 phases per side of 32k / 16k (576k in
    all), half the budget per phase and more phases, so that how the gain of one more phase falls
    with the phases and with the budget per phase can be read off the two; quick: CI-sized. ``size`` wins over ``quick``."""
    size = size or ("quick" if quick else "full")
    if size not in SIZES:
        raise ValueError(f"size={size!r}: one of {list(SIZES)}")
    if size == "quick":
        return sg.StackelbergConfig(
            scenario={"num_gus": 6, "num_uavs": 2, "episode_length": 20},
            phases=2,
            leader_timesteps=1280,
            follower_timesteps=1280,
            leader_ppo=QUICK_PPO,
            follower_ppo=QUICK_PPO,
            eval_envs=8,
            log=False,
        )
    if size == "long":
        return sg.StackelbergConfig(
            phases=12, leader_timesteps=32_000, follower_timesteps=16_000, eval_envs=32
        )
    return sg.StackelbergConfig(
        phases=5, leader_timesteps=64_000, follower_timesteps=32_000, eval_envs=32
    )


def schemes(quick: bool) -> tuple[str, ...]:
    """Mode switching (the paper's figure) and no jamming (what switching defends against)."""
    return ("mode_switching", "no_jamming")


CURVE_KEYS = ("leader_reward", "follower_reward", "secure_throughput", "eavesdropped")
GAIN_KEYS = ("leader", "follower", "leader_under_new_follower", "follower_under_new_leader")


def summarise(runs: list[dict]) -> dict:
    """The seeds of one scheme's batch -> curves, per-phase evaluations and gains as mean and
    95% CI."""
    step = np.asarray(runs[0]["curves"]["step"])
    curves = {"step": step, "phase": runs[0]["curves"]["phase"], "side": runs[0]["curves"]["side"]}
    for k in CURVE_KEYS:
        mean, half = common.mean_ci([r["curves"][k] for r in runs])
        curves[k] = {"mean": mean, "ci95": half}
    phases = []
    for i, p in enumerate(runs[0]["phases"]):
        row = {
            "index": i,
            "side": p["side"],
            "start_step": p["start_step"],
            "end_step": p["end_step"],
        }
        for k in CURVE_KEYS:
            mean, half = common.mean_ci([r["phases"][i]["eval"][k] for r in runs])
            row[k] = {"mean": float(mean), "ci95": float(half)}
        phases.append(row)
    initial = {k: float(np.mean([r["initial_eval"][k] for r in runs])) for k in CURVE_KEYS}
    phase_gains = []
    for i, p in enumerate(runs[0]["phases"]):
        k = f"{p['side']}_reward"
        # the side's reward against the opponent it now faces, before this phase trained it
        # (the previous phase's evaluation: the opponent was just updated, this side not yet)
        # and after; all evaluations use the same fixed rollouts, so the pair is paired
        before = np.array(
            [(r["phases"][i - 1]["eval"] if i else r["initial_eval"])[k] for r in runs]
        )
        after = np.array([r["phases"][i]["eval"][k] for r in runs])
        mean, half = common.mean_ci(after - before)
        scale = abs(float(before.mean())) or 1.0
        phase_gains.append(
            {
                "index": i,
                "side": p["side"],
                "before": float(before.mean()),
                "after": float(after.mean()),
                "gain": {"mean": float(mean), "ci95": float(half)},
                # relative to |mean before| (a ratio of means: per-seed ratios explode near 0)
                "relative_gain": {"mean": float(mean) / scale, "ci95": float(half) / scale},
            }
        )
    equilibrium = {}
    for name in GAIN_KEYS:
        equilibrium[name] = {}
        for k in ("before", "after", "gain", "relative_gain"):
            mean, half = common.mean_ci([r["equilibrium"][name][k] for r in runs])
            equilibrium[name][k] = {"mean": float(mean), "ci95": float(half)}
        equilibrium[name]["per_seed_gain_se"] = [r["equilibrium"][name]["gain_se"] for r in runs]
    # a phase's seconds are the whole batch's: each seed's share is 1 / len(runs) of them
    seconds = [sum(p["seconds"] for p in r["phases"]) / len(runs) for r in runs]
    return {
        "curves": curves,
        "phases": phases,
        "initial_eval": initial,
        "phase_gains": phase_gains,
        "equilibrium": equilibrium,
        "seeds": len(runs),
        "train_seconds_per_seed": seconds,
    }


SUMMARY_KEYS = ("experiment", "size", "commit", "dirty", "versions", "python", "config", "seeds")


def slim(result: dict) -> dict:
    """The run's result without its raw curves: provenance, and per scheme the per-phase gains,
    the equilibrium diagnostic and the last phase's evaluation (what docs/results holds and
    ``jaxdt report`` renders)."""
    out = {k: result[k] for k in SUMMARY_KEYS if k in result}
    out["wall_s"] = result["wall_s"]
    out["schemes"] = {
        scheme: {
            "phase_gains": r["phase_gains"],
            "equilibrium": r["equilibrium"],
            "final": r["phases"][-1],
        }
        for scheme, r in result["results"].items()
    }
    return out


def episode_smooth(values, phase, window: int) -> np.ndarray:
    """Trailing mean over ``window`` updates within each phase.

    All envs of a rollout start together, so with T > num_steps consecutive updates see
    different parts of the episode (a sawtooth of period T / num_steps updates): the figure
    averages over one episode's worth of updates.
    """
    v, phase = np.asarray(values, float), np.asarray(phase)
    out = np.empty_like(v)
    for i in range(v.size):
        j = i
        while j > i - window + 1 and j > 0 and phase[j - 1] == phase[i]:
            j -= 1
        out[i] = v[j : i + 1].mean()
    return out


def plot(results: dict, path, window: int = 1) -> None:
    names = list(results)
    fig, axes = plots.plt.subplots(1, len(names) + 2, figsize=(5.5 * len(names) + 9.5, 4))
    for ax, name in zip(axes, names):
        r = results[name]
        c = r["curves"]
        for p in r["phases"]:
            if p["side"] == "follower":
                ax.axvspan(p["start_step"], p["end_step"], color="tab:red", alpha=0.07, lw=0)
        for k, label, color in (
            ("leader_reward", "LE-UAVs r_c (18)", "tab:blue"),
            ("follower_reward", "EA-UAV (19)", "tab:red"),
        ):
            smooth = [episode_smooth(c[k][s], c["phase"], window) for s in ("mean", "ci95")]
            plots.band(ax, c["step"], *smooth, label, color)
        ends = [p["end_step"] for p in r["phases"]]
        ax.plot(
            ends, [p["leader_reward"]["mean"] for p in r["phases"]], "o", color="tab:blue", ms=4
        )
        ax.plot(
            ends, [p["follower_reward"]["mean"] for p in r["phases"]], "o", color="tab:red", ms=4
        )
        ax.set(
            xlabel="training step (both sides)",
            ylabel=f"mean reward per slot ({window}-update mean)",
            title=f"{name} (n={r['seeds']}; shaded: EA-UAV phases)",
        )
        ax.legend(fontsize=8)
    ax = axes[-2]
    for name in names:
        for side, marker in (("leader", "o-"), ("follower", "s--")):
            rows = [g for g in results[name]["phase_gains"] if g["side"] == side]
            ax.errorbar(
                [1 + g["index"] // 2 for g in rows],
                [100 * g["relative_gain"]["mean"] for g in rows],
                yerr=[100 * g["relative_gain"]["ci95"] for g in rows],
                fmt=marker,
                color=plots.COLORS.get(name),
                capsize=2,
                ms=4,
                label=f"{name}: {'LE-UAVs' if side == 'leader' else 'EA-UAV'}",
            )
    ax.axhline(0, color="k", lw=0.8)
    ax.axhspan(-5, 5, color="k", alpha=0.06, lw=0)  # the 5% a converged side stays within
    # linear within +-10%, logarithmic beyond: the first phases gain hundreds of percent
    ax.set_yscale("symlog", linthresh=10)
    ax.set(
        xlabel="phase of the side",
        ylabel="gain of the phase (% of its reward before)",
        title="gain of each best-response phase",
    )
    ax.legend(fontsize=7)
    ax = axes[-1]
    width = 0.8 / len(names)
    for i, name in enumerate(names):
        eq = results[name]["equilibrium"]
        vals = [eq["leader"]["relative_gain"], eq["follower"]["relative_gain"]]
        ax.bar(
            np.arange(2) + i * width,
            [100 * v["mean"] for v in vals],
            width,
            yerr=[100 * v["ci95"] for v in vals],
            label=name,
            color=plots.COLORS.get(name),
            capsize=3,
        )
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xticks(np.arange(2) + width * (len(names) - 1) / 2, ["LE-UAVs", "EA-UAV"])
    ax.set(ylabel="gain of one more best response (%)", title="equilibrium diagnostic")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plots.plt.close(fig)


def run(
    name: str, out="runs", quick: bool = False, seeds: int | None = None, size: str | None = None
):
    size = size or ("quick" if quick else "full")
    seeds = seeds or (1 if size == "quick" else 5)
    tag = name + ("" if size == "full" else f"-{size}")
    folder = common.experiment_dir(out, tag, False)
    base = base_config(size=size)
    results, raw = {}, {}
    t0 = time.perf_counter()
    # each scheme's finished batch is cached: a stopped run resumes with the schemes it had not
    # finished, and its cost is the compute of every batch, whichever process ran it
    cache = pathlib.Path(out) / ".cache" / tag
    walls = {}
    for scheme in schemes(quick):
        cfg = sg.with_scheme(base, scheme)

        def compute(cfg=cfg):
            t = time.perf_counter()
            runs = sg.train_stackelberg_batch(cfg, sg.seed_keys(seeds))  # one batch per scheme
            for out_s in runs:  # drop what is not JSON (networks, the config object)
                for k in ("leader_params", "follower_params", "config"):
                    out_s.pop(k)
            return {"runs": runs_io.to_jsonable(runs), "wall_s": time.perf_counter() - t}

        batch = common.cached(cache, ("stackelberg", repr(cfg), seeds), compute)
        results[scheme] = summarise(batch["runs"])
        raw[scheme] = batch["runs"]
        walls[scheme] = batch["wall_s"]
    wall = sum(walls.values()) + max(0.0, time.perf_counter() - t0 - sum(walls.values()))
    result = {"experiment": tag, "size": size, "results": results, "runs": raw}
    result = provenance.stamp(result, {"size": size, **dataclasses.asdict(base)}, seeds, wall)
    common.save(folder, name, result)
    common.save(folder, f"{name}_summary", slim(result))
    with open(folder / f"{name}.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            ["scheme", "step", "phase", "side"]
            + [f"{k}_{s}" for k in CURVE_KEYS for s in ("mean", "ci95")]
        )
        for scheme, r in results.items():
            c = r["curves"]
            for i, x in enumerate(c["step"]):
                w.writerow(
                    [scheme, int(x), c["phase"][i], c["side"][i]]
                    + [c[k][s][i] for k in CURVE_KEYS for s in ("mean", "ci95")]
                )
    scenario = base.scenario_config()
    steps = min(base.ppo_config(side).num_steps for side in ("leader", "follower"))
    plot(results, folder / f"{name}.png", window=max(1, -(-scenario.episode_length // steps)))
    for scheme, r in results.items():
        eq = r["equilibrium"]
        last = r["phases"][-1]
        print(
            f"  {scheme:15s} final leader {last['leader_reward']['mean']:7.3f} ± {last['leader_reward']['ci95']:.3f}  "
            f"follower {last['follower_reward']['mean']:6.3f} ± {last['follower_reward']['ci95']:.3f}  |  "
            f"one more BR: leader {100 * eq['leader']['relative_gain']['mean']:+.1f}%  "
            f"follower {100 * eq['follower']['relative_gain']['mean']:+.1f}%"
        )
    return folder
