"""The paper's Fig. 3: web frames beside the teacher's plans for several (speed, command)
queries on bird's-eye-view axes in metres (x forward up the page, y left to the left)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from selfd.data.pseudo import PseudoLabels
from selfd.data.schema import COMMANDS
from selfd.data.store import Store

COLOURS = {0: "tab:blue", 1: "tab:green", 2: "tab:red"}  # left, forward, right


def pick_frames(labels: PseudoLabels, n: int) -> list[int]:
    """n frame rows spread over the set, preferring frames with the most queries."""
    frames, counts = np.unique(labels.frames, return_counts=True)
    rich = frames[counts == counts.max()]
    return [int(f) for f in rich[np.linspace(0, len(rich) - 1, min(n, len(rich))).astype(int)]]


def plot_whatif(frames: Store, labels: PseudoLabels, path: str | Path, n: int = 3) -> str:
    """PNG with one row per picked frame: the image, then every query's plan on BEV axes."""
    from matplotlib.figure import Figure

    picked = pick_frames(labels, n)
    fig = Figure(figsize=(8, 3 * len(picked)), dpi=100)
    for i, frame in enumerate(picked):
        image_ax, bev = fig.add_subplot(len(picked), 2, 2 * i + 1), fig.add_subplot(len(picked), 2, 2 * i + 2)
        image_ax.imshow(frames.image(frame))
        image_ax.set_axis_off()
        image_ax.set_title(f"web frame {frame}", fontsize=9)
        for j in np.flatnonzero(labels.frames == frame):
            wp = labels.waypoints[j]
            c = int(labels.commands[j])
            bev.plot(-wp[:, 1], wp[:, 0], "o-", ms=2, lw=1, color=COLOURS[c])
            bev.annotate(f"{labels.speeds[j]:.0f}", (-wp[-1, 1], wp[-1, 0]), fontsize=6, color=COLOURS[c])
        bev.plot(0, 0, "k^", ms=8)
        bev.set(aspect="equal", xlabel="lateral (m, left <)", ylabel="forward (m)")
        bev.grid(alpha=0.3)
        handles = [bev.plot([], [], color=COLOURS[k], label=name)[0] for k, name in enumerate(COMMANDS)]
        bev.legend(handles=handles, fontsize=7, loc="lower right", title="command (speed m/s)", title_fontsize=7)
    fig.suptitle("What-if pseudo-labels: the teacher's plan per (speed, command) query", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return str(path)
