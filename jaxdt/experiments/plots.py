"""Matplotlib figures (Agg backend: no display needed)."""

from __future__ import annotations

import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

COLORS = {"dt-rppo": "tab:red", "dt-ppo": "tab:blue", "ideal-ppo": "tab:green",
          "mode_switching": "tab:red", "fixed_jamming": "tab:orange", "no_jamming": "tab:gray"}  # fmt: skip


def band(ax, x, mean, half, label, color=None):
    x, mean, half = map(np.asarray, (x, mean, half))
    ax.plot(x, mean, label=label, color=color)
    ax.fill_between(x, mean - half, mean + half, alpha=0.2, color=color)


def lines_figure(values, lines: dict, metrics, xlabel: str, path: pathlib.Path, titles: dict | None = None):
    """One panel per metric: each line {metric: {"mean": [V], "ci95": [V]}} vs ``values`` with
    95% CI error bars. -> path."""
    fig, axes = plt.subplots(1, len(metrics), figsize=(5.5 * len(metrics), 4), squeeze=False)
    for ax, m in zip(axes[0], metrics):
        for label, line in lines.items():
            base = label.split(" ")[0]  # a variant such as "ideal-ppo x100" takes its method's colour
            variant = label != base and base in COLORS
            ax.errorbar(values, line[m]["mean"], yerr=line[m]["ci95"], marker="s" if variant else "o", capsize=3,
                        label=label, color=COLORS.get(base), linestyle="--" if variant else "-")  # fmt: skip
        ax.set(xlabel=xlabel, ylabel=f"{m.replace('_', ' ')} (Mbit/slot)", title=(titles or {}).get(m, ""))
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def training_curves(histories, path: pathlib.Path) -> pathlib.Path:
    """Real secure throughput vs interactions (+ twin channel error when present), of one run
    (a history dict) or of several seeds (a list: mean and 95% CI band, labelled n=...)."""
    from jaxdt.stats import mean_ci

    hs = [histories] if isinstance(histories, dict) else list(histories)
    first = hs[0]
    has_err = bool(first.get("channel_error_db"))
    fig, axes = plt.subplots(1, 2 if has_err else 1, figsize=(11 if has_err else 6, 4), squeeze=False)
    ax = axes[0, 0]
    x = np.asarray(first["interactions"], float)
    label = f"{first['method']} (n={len(hs)})"
    mean, half = mean_ci([h["secure_throughput"] for h in hs])
    band(ax, x, mean, half, label, COLORS.get(first["method"]))
    ax.set(xlabel="real interactions", ylabel="secure throughput (Mbit/slot)",
           title=f"{first['method']}: training deployments")  # fmt: skip
    ax.legend()
    if has_err:
        ax = axes[0, 1]
        mean, half = mean_ci([h["channel_error_db"] for h in hs])
        band(ax, np.mean([h["samples"] for h in hs], axis=0), mean, half, label, COLORS.get(first["method"]))
        ax.set(xlabel="|M| (fusion-buffer samples)", ylabel="channel-map error (dB)", title="twin fidelity")
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def sweep_figure(result: dict, path: pathlib.Path) -> pathlib.Path:
    """A sweep: each metric vs the grid's first field, one line per combination of the others."""
    names = list(result["grid"])
    x_name, rest = names[0], names[1:]
    metrics = ("secure_throughput", "throughput", "eavesdropped")
    fig, axes = plt.subplots(1, len(metrics), figsize=(5 * len(metrics), 4), squeeze=False)
    groups: dict = {}
    for i, p in enumerate(result["points"]):
        groups.setdefault(tuple(p[n] for n in rest), []).append(i)
    for ax, m in zip(axes[0], metrics):
        for label, idx in groups.items():
            xs = [result["points"][i][x_name] for i in idx]
            name = ", ".join(f"{n}={v}" for n, v in zip(rest, label)) or m
            color = COLORS.get(label[0]) if label and isinstance(label[0], str) else None
            ax.errorbar(xs, [result[m]["mean"][i] for i in idx], yerr=[result[m]["ci95"][i] for i in idx],
                        marker="o", capsize=3, label=name, color=color)  # fmt: skip
        ax.set(xlabel=x_name, ylabel=f"{m.replace('_', ' ')} (Mbit/slot)",
               title=f"{m.replace('_', ' ')} (n={result['seeds']} seeds, 95% CI)")  # fmt: skip
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
