"""Matplotlib figures for runs, sweeps and the paper's experiments.

The figures are ``matplotlib.figure.Figure`` objects created without pyplot, so importing this
module chooses no backend: a notebook in Jupyter keeps its inline backend and shows the figures,
while scripts and tests (``MPLBACKEND=Agg``) write PNGs without a display. Every figure has axis
labels and a legend.

``plots.plt`` (``matplotlib.pyplot``, imported on first use) stays available for the experiment
modules that still build their figures with ``plots.plt.subplots``.
"""

from __future__ import annotations

import pathlib

import numpy as np
from matplotlib.figure import Figure

COLORS = {
    "dt-rppo": "tab:red",
    "dt-ppo": "tab:blue",
    "ideal-ppo": "tab:green",
    "mode_switching": "tab:red",
    "fixed_jamming": "tab:orange",
    "no_jamming": "tab:gray",
}


def __getattr__(name: str):
    # PEP 562: pyplot only when a caller asks for it, so importing plots sets up no pyplot state
    if name == "plt":
        import matplotlib.pyplot

        return matplotlib.pyplot
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def figure(ncols: int = 1, figsize=(6, 4)) -> tuple[Figure, np.ndarray]:
    """A pyplot-free figure with ``ncols`` panels in one row. -> (fig, axes [ncols])."""
    fig = Figure(figsize=figsize)
    axes = fig.subplots(1, ncols, squeeze=False)[0]
    return fig, axes


def save(fig: Figure, path: pathlib.Path, dpi: int = 110, rect=None) -> pathlib.Path:
    """Lay out (the panels inside ``rect``, figure coordinates; None: all of it), write and
    return ``path``. No pyplot figure manager holds ``fig``, so nothing needs closing: it is freed
    with its last reference."""
    fig.tight_layout(rect=rect)
    fig.savefig(path, dpi=dpi)
    return pathlib.Path(path)


def band(ax, x, mean, half, label, color=None):
    """A mean line with a shaded +-half band; x, mean, half: [N]."""
    x, mean, half = map(np.asarray, (x, mean, half))
    (line,) = ax.plot(x, mean, label=label, color=color)
    # the line's colour: with color=None the band would take the next colour of the cycle
    ax.fill_between(x, mean - half, mean + half, alpha=0.2, color=line.get_color())


def lines_figure(
    values, lines: dict, metrics, xlabel: str, path: pathlib.Path, titles: dict | None = None
) -> pathlib.Path:
    """One panel per metric, one line per entry of ``lines`` with 95% CI error bars. -> path.

    ``values`` [V]: the x positions; ``lines``: {label: {metric: {"mean": [V], "ci95": [V]}}}.
    A label "method variant" (e.g. "ideal-ppo x100") is drawn dashed in its method's colour.
    """
    fig, axes = figure(len(metrics), figsize=(5.5 * len(metrics), 4))
    for ax, m in zip(axes, metrics):
        for label, line in lines.items():
            base = label.split(" ")[0]
            variant = label != base and base in COLORS
            ax.errorbar(
                values,
                line[m]["mean"],
                yerr=line[m]["ci95"],
                marker="s" if variant else "o",
                capsize=3,
                label=label,
                color=COLORS.get(base),
                linestyle="--" if variant else "-",
            )
        ax.set(
            xlabel=xlabel,
            ylabel=f"{m.replace('_', ' ')} (Mbit/slot)",
            title=(titles or {}).get(m, ""),
        )
        ax.legend()
    return save(fig, path, dpi=120)


def training_curves(histories, path: pathlib.Path) -> pathlib.Path:
    """Training deployments: real secure throughput vs real interactions, and the twin's
    channel-map error vs the fusion buffer's size when the history has it. -> path.

    ``histories``: one run's history dict, or a list of them (seeds: mean and 95% CI band,
    labelled n=...). Each: {"method", "interactions" [R], "secure_throughput" [R]} and
    optionally {"samples" [R], "channel_error_db" [R]} (R = rounds).
    """
    from jaxdt.stats import mean_ci

    hs = [histories] if isinstance(histories, dict) else list(histories)
    first, method = hs[0], hs[0]["method"]
    has_err = bool(first.get("channel_error_db"))
    fig, axes = figure(2 if has_err else 1, figsize=(11 if has_err else 6, 4))
    label = f"{method}, real env (n={len(hs)})"
    mean, half = mean_ci([h["secure_throughput"] for h in hs])
    band(axes[0], first["interactions"], mean, half, label, COLORS.get(method))
    axes[0].set(
        xlabel="real interactions",
        ylabel="secure throughput (Mbit/slot)",
        title=f"{method}: training deployments",
    )
    axes[0].legend()
    if has_err:
        mean, half = mean_ci([h["channel_error_db"] for h in hs])
        samples = np.mean([h["samples"] for h in hs], axis=0)
        band(axes[1], samples, mean, half, f"twin vs real channel (n={len(hs)})")
        axes[1].set(
            xlabel="|M| (fusion-buffer samples)",
            ylabel="channel-map error (dB)",
            title="twin fidelity",
        )
        axes[1].legend()
    return save(fig, path)


def sweep_figure(result: dict, path: pathlib.Path) -> pathlib.Path:
    """A sweep: each metric vs the grid's first field, one line per combination of the others.

    ``result``: {"grid": {field: [...]}, "points": [{field: value}] (P), "seeds",
    metric: {"mean": [P], "ci95": [P]}} as ``jaxdt.sweep`` returns it. -> path.
    """
    names = list(result["grid"])
    x_name, rest = names[0], names[1:]
    metrics = ("secure_throughput", "throughput", "eavesdropped")
    fig, axes = figure(len(metrics), figsize=(5 * len(metrics), 4))
    groups: dict = {}
    for i, p in enumerate(result["points"]):
        groups.setdefault(tuple(p[n] for n in rest), []).append(i)
    for ax, m in zip(axes, metrics):
        for label, idx in groups.items():
            xs = [result["points"][i][x_name] for i in idx]
            name = ", ".join(f"{n}={v}" for n, v in zip(rest, label)) or m.replace("_", " ")
            color = COLORS.get(label[0]) if label and isinstance(label[0], str) else None
            ax.errorbar(
                xs,
                [result[m]["mean"][i] for i in idx],
                yerr=[result[m]["ci95"][i] for i in idx],
                marker="o",
                capsize=3,
                label=name,
                color=color,
            )
        ax.set(
            xlabel=x_name,
            ylabel=f"{m.replace('_', ' ')} (Mbit/slot)",
            title=f"{m.replace('_', ' ')} (n={result['seeds']} seeds, 95% CI)",
        )
        ax.legend(fontsize=7)
    return save(fig, path)
