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


def training_curves(history: dict, path: pathlib.Path) -> pathlib.Path:
    """One run: real secure throughput vs interactions (+ twin channel error when present)."""
    has_err = bool(history.get("channel_error_db"))
    fig, axes = plt.subplots(1, 2 if has_err else 1, figsize=(11 if has_err else 6, 4), squeeze=False)
    ax = axes[0, 0]
    ax.plot(history["interactions"], history["secure_throughput"], "o-", color=COLORS.get(history["method"]))
    ax.set(xlabel="real interactions", ylabel="secure throughput (Mbit/slot)", title=history["method"])
    if has_err:
        ax = axes[0, 1]
        ax.plot(history["samples"], history["channel_error_db"], "s-")
        ax.set(xlabel="|M| (fusion-buffer samples)", ylabel="channel-map error (dB)", title="twin fidelity")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
