"""An animated GIF of one deployment: where the UAVs and the EA-UAV fly, who jams, who relays.

    traces = rollout.deploy_traces(env, params, act, actor_params, key, slots)
    animation.deployment_gif(traces, "runs/demo/deployment.gif", area_size=2000.0)

A still figure can show the trajectories but not *when* a UAV jams or how the relay tree changes
slot by slot; an animation shows both. Each frame draws, for slot ``t``:

- every LE-UAV's trail (its last ``trail`` positions) and its current position, as a filled
  circle while it transmits and a red cross while it jams;
- the EA-UAV's trail and position (black, dashed);
- one arrow per transmitting UAV to its next hop (the base station or another UAV).

The figure is a ``matplotlib.figure.Figure`` on an Agg canvas (no pyplot, no backend chosen).
What stays (axes, ticks, legend, ground users, the base station) is drawn once; each frame
restores that background and draws only what moves (matplotlib's blitting: ``copy_from_bbox``,
``restore_region``, ``draw_artist``), and Pillow writes the frames. ``FuncAnimation.save`` would
redraw the whole figure, text and ticks included, for every frame, which is most of the cost of
a GIF. Long deployments are subsampled to at most ``max_frames`` frames at a low dpi, so writing
a GIF stays cheap enough to do after every ``jaxdt train``.
"""

from __future__ import annotations

import pathlib

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

__all__ = ["deployment_gif", "frame_slots"]


def frame_slots(num_slots: int, max_frames: int) -> np.ndarray:
    """The slots drawn as frames: all of them, or ``max_frames`` evenly spaced ones (first and
    last included) when there are more. -> int array [F], F = min(num_slots, max_frames)."""
    if num_slots <= max_frames:
        return np.arange(num_slots)
    return np.unique(np.linspace(0, num_slots - 1, max_frames).round().astype(int))


def deployment_gif(
    traces: dict,
    path: str | pathlib.Path,
    area_size: float,
    bs_pos=(0.0, 0.0),
    gu_pos=None,
    *,
    max_frames: int = 80,
    trail: int = 15,
    fps: int = 8,
    dpi: int = 60,
) -> pathlib.Path:
    """Write an animated GIF of a deployment to ``path`` and return ``path``.

    ``traces``: arrays over slots, as ``jaxdt.experiments.common.deploy_traces`` returns them
    (other keys are ignored):

    - ``uav_pos`` [T, Z, 2]: LE-UAV positions (m);
    - ``ea_pos`` [T, 2]: EA-UAV position (m);
    - ``jam`` [T, Z]: 1 (or True) where UAV z jams in slot t;
    - ``next_hop`` [T, Z]: the relay target in the F-index convention: 0 = the base station,
      k > 0 = UAV k - 1, a negative value = no relay (e.g. a jamming UAV).

    ``area_size``: side of the square area (m), the axis limits. ``bs_pos`` [2]: the base station
    (``ScenarioConfig.bs_x, bs_y``). ``gu_pos`` [Q, 2] or None: ground users, drawn as grey dots.
    ``max_frames``: at most this many frames (slots are subsampled evenly); ``trail``: how many
    past *frames* each trail shows; ``fps``, ``dpi``: GIF speed and resolution.
    """
    path = pathlib.Path(path)
    uav = np.asarray(traces["uav_pos"], np.float64)
    ea = np.asarray(traces["ea_pos"], np.float64)
    jam = np.asarray(traces["jam"]).astype(bool)
    hop = np.asarray(traces["next_hop"]).astype(int)
    num_slots, num_uavs = uav.shape[:2]
    if not (ea.shape == (num_slots, 2) and jam.shape == hop.shape == (num_slots, num_uavs)):
        raise ValueError(
            f"deployment_gif: traces disagree on [T, Z]: uav_pos {uav.shape}, ea_pos {ea.shape}, "
            f"jam {jam.shape}, next_hop {hop.shape}"
        )
    if num_slots == 0:
        raise ValueError("deployment_gif: traces hold no slots")
    bs = np.asarray(bs_pos, np.float64).reshape(2)
    slots = frame_slots(num_slots, max_frames)

    fig = Figure(figsize=(5, 5), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.set(xlim=(0, area_size), ylim=(0, area_size), aspect="equal", xlabel="x (m)", ylabel="y (m)")
    if gu_pos is not None:
        g = np.asarray(gu_pos, np.float64).reshape(-1, 2)
        ax.scatter(g[:, 0], g[:, 1], s=8, color="0.6", label="GU")
    ax.plot([bs[0]], [bs[1]], "^", ms=11, color="tab:purple", label="BS")
    colors = [f"C{z % 10}" for z in range(num_uavs)]
    trails = [
        ax.plot([], [], "-", lw=1.2, color=c, label=f"UAV-{z + 1}")[0] for z, c in enumerate(colors)
    ]
    heads = [ax.plot([], [], "o", ms=7, color=c)[0] for c in colors]
    ea_trail = ax.plot([], [], "k--", lw=1.2, label="EA-UAV")[0]
    ea_head = ax.plot([], [], "kD", ms=7)[0]
    # legend-only proxies for what the markers mean
    ax.plot([], [], "x", color="tab:red", ms=9, mew=2.5, label="jamming")
    ax.plot([], [], "-", color="tab:purple", label="relay link")
    ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    title = ax.set_title("")
    moving = [*trails, *heads, ea_trail, ea_head, title]
    for a in moving:
        a.set_animated(True)  # left out of the background, drawn per frame
    arrows: list = []

    def draw(i: int):
        t = slots[i]
        lo = slots[max(0, i - trail)]
        for a in arrows:
            a.remove()
        arrows.clear()
        for z in range(num_uavs):
            trails[z].set_data(uav[lo : t + 1, z, 0], uav[lo : t + 1, z, 1])
            heads[z].set_data([uav[t, z, 0]], [uav[t, z, 1]])
            if jam[t, z]:
                heads[z].set(marker="x", color="tab:red", mew=2.5, ms=9)
            else:
                heads[z].set(marker="o", color=colors[z], mew=1.0, ms=7)
            k = hop[t, z]
            if k < 0 or jam[t, z] or k > num_uavs:
                continue
            dst = bs if k == 0 else uav[t, k - 1]
            arrows.append(
                ax.annotate(
                    "",
                    dst,
                    uav[t, z],
                    arrowprops={"arrowstyle": "->", "color": "tab:purple", "lw": 1.3},
                    animated=True,
                )
            )
        ea_trail.set_data(ea[lo : t + 1, 0], ea[lo : t + 1, 1])
        ea_head.set_data([ea[t, 0]], [ea[t, 1]])
        title.set_text(f"slot {t + 1} / {num_slots}: {int(jam[t].sum())} jamming")
        return [*trails, *heads, ea_trail, ea_head, title, *arrows]

    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    frames = []
    for i in range(len(slots)):
        canvas.restore_region(background)
        for a in draw(i):
            ax.draw_artist(a)
        # a copy: the canvas's buffer is overwritten by the next frame
        frames.append(Image.fromarray(np.array(canvas.buffer_rgba())))
    path.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(
        path, save_all=True, append_images=frames[1:], duration=round(1000 / fps), loop=0
    )
    return path
