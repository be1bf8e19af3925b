"""Figures: importing the plotting code picks no matplotlib backend (so notebooks show plots),
every figure of plots.py has axis labels and a legend, and the deployment GIF is an animation."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from jaxdt.experiments import animation, plots


def test_importing_plots_chooses_no_backend():
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    code = (
        "import sys, matplotlib\n"
        "import jaxdt.experiments.plots, jaxdt.experiments.animation\n"
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'\n"
        "assert matplotlib.rcParams._get_backend_or_none() is None, matplotlib.get_backend()\n"
        "from jaxdt.experiments import plots\n"
        "assert plots.plt is sys.modules['matplotlib.pyplot']\n"
    )
    subprocess.run([sys.executable, "-c", code], env=env, check=True, timeout=120)


def _labelled(fig):
    for ax in fig.axes:
        assert ax.get_xlabel() and ax.get_ylabel(), ax.get_title()
        assert ax.get_legend() is not None and ax.get_legend().get_texts(), ax.get_title()


@pytest.fixture
def figures(monkeypatch):
    """The Figure objects plots.py saves, in order."""
    saved = []
    real = plots.save

    def record(fig, path, dpi=110):
        saved.append(fig)
        return real(fig, path, dpi)

    monkeypatch.setattr(plots, "save", record)
    return saved


def test_every_plots_figure_has_labels_and_a_legend(figures, tmp_path):
    stats = {"mean": [1.0, 2.0], "ci95": [0.1, 0.2]}
    metrics = ("secure_throughput", "eavesdropped")
    lines = {
        "dt-rppo": dict.fromkeys(metrics, stats),
        "ideal-ppo x100": dict.fromkeys(metrics, stats),
    }
    plots.lines_figure([10, 20], lines, metrics, "jamming power (dBm)", tmp_path / "lines.png")
    for err in ([], [3.0, 2.0]):
        history = {
            "method": "dt-rppo",
            "interactions": [1, 2],
            "secure_throughput": [0.5, 0.7],
            "samples": [10, 20],
            "channel_error_db": err,
        }
        plots.training_curves(history, tmp_path / f"training{len(err)}.png")
    sweep = {
        "grid": {"jamming_power_dbm": [10, 20], "method": ["dt-rppo", "dt-ppo"]},
        "seeds": 2,
        "points": [
            {"jamming_power_dbm": p, "method": m} for m in ("dt-rppo", "dt-ppo") for p in (10, 20)
        ],
        **{
            m: {"mean": [1, 2, 3, 4], "ci95": [0.1] * 4}
            for m in ("secure_throughput", "throughput", "eavesdropped")
        },
    }
    plots.sweep_figure(sweep, tmp_path / "sweep.png")
    assert len(figures) == 4
    for fig in figures:
        _labelled(fig)
    assert all(
        (tmp_path / n).stat().st_size > 0 for n in ("lines.png", "training2.png", "sweep.png")
    )


def synthetic_traces(slots=30, uavs=3, seed=0) -> dict:
    rng = np.random.default_rng(seed)
    uav = np.cumsum(rng.normal(0, 40, (slots, uavs, 2)), axis=0) + 1000.0
    hop = rng.integers(-1, uavs + 1, (slots, uavs))
    hop[:, 0] = 0  # UAV-1 relays to the BS
    return {
        "uav_pos": np.clip(uav, 0, 2000),
        "ea_pos": np.clip(np.cumsum(rng.normal(0, 40, (slots, 2)), axis=0) + 900.0, 0, 2000),
        "jam": rng.random((slots, uavs)) < 0.3,
        "next_hop": hop,
        "reward": rng.random(slots),  # ignored
    }


def test_deployment_gif_is_an_animation(tmp_path):
    traces = synthetic_traces()
    gu = np.random.default_rng(1).uniform(0, 2000, (10, 2))
    path = animation.deployment_gif(
        traces, tmp_path / "sub" / "deployment.gif", 2000.0, (0.0, 0.0), gu
    )
    assert path == tmp_path / "sub" / "deployment.gif" and path.is_file()
    with Image.open(path) as im:
        assert im.format == "GIF" and im.n_frames == 30
        first = np.asarray(im.convert("RGB"))
        im.seek(im.n_frames - 1)
        last = np.asarray(im.convert("RGB"))
    # the frames are drawn on one canvas: each must be its own slot, not the last one drawn
    assert first.shape == (300, 300, 3) and not np.array_equal(first, last)


def test_deployment_gif_subsamples_long_deployments(tmp_path):
    traces = synthetic_traces(slots=500, uavs=2)
    traces["jam"] = traces["jam"].astype(np.int32)  # 0/1 as well as bool
    path = animation.deployment_gif(traces, tmp_path / "long.gif", 2000.0, max_frames=12, dpi=40)
    with Image.open(path) as im:
        assert 1 < im.n_frames <= 12
    assert list(animation.frame_slots(500, 12)[[0, -1]]) == [0, 499]


def test_deployment_gif_rejects_mismatched_traces(tmp_path):
    traces = synthetic_traces()
    traces["jam"] = traces["jam"][:, :2]
    with pytest.raises(ValueError, match="disagree"):
        animation.deployment_gif(traces, tmp_path / "x.gif", 2000.0)
