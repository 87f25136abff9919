"""The paper's Fig. 3: web frames beside the teacher's plans for several (speed, command)
queries on bird's-eye-view axes in metres (x forward up the page, y left to the left)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from selfd.data.pseudo import PseudoLabels
from selfd.data.schema import COMMANDS
from selfd.data.store import Store

COLOURS = {0: "tab:blue", 1: "tab:green", 2: "tab:red"}  # left, forward, right
SHADES = {0: "Blues", 1: "Greens", 2: "Reds"}  # the same hues, light (slow query) to dark (fast)
_LABEL_GAP_M = 0.6  # a speed label this close to one already drawn would cover it: left out


def pick_frames(labels: PseudoLabels, n: int) -> list[int]:
    """n frame rows spread over the set, preferring frames with the most queries."""
    frames, counts = np.unique(labels.frames, return_counts=True)
    rich = frames[counts == counts.max()]
    return [int(f) for f in rich[np.linspace(0, len(rich) - 1, min(n, len(rich))).astype(int)]]


def _plan_order(waypoints: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Longest plans first, so that a shorter plan along the same path is drawn over it, not under."""
    reach = np.linalg.norm(waypoints[rows, -1], axis=1)
    return rows[np.argsort(-reach, kind="stable")]


def side_by_side(path: np.ndarray, rank: float, gap: float) -> np.ndarray:
    """`path` (n x 2, plot coordinates) moved `rank * gap` along its normals: plans of one
    command lie along one path (a faster one is a longer stretch of it) and would cover each other."""
    tangent = np.gradient(path, axis=0)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    return path + rank * gap * normal / np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)


def draw_plans(bev, labels: PseudoLabels, frame: int, v_max: float, gap: float) -> None:
    """Every query's plan of one frame, from the ego at the origin: hue = command, shade = speed,
    a dot per waypoint (their spacing is the speed); plans of one command `gap` apart, fastest in
    the middle; each end labelled with its speed unless another label is there already."""
    from matplotlib import colormaps
    rows = np.flatnonzero(labels.frames == frame)
    rank = np.zeros(len(labels.speeds))
    for c in np.unique(labels.commands[rows]):
        same = rows[labels.commands[rows] == c]
        rank[same[np.argsort(labels.speeds[same], kind="stable")]] = np.arange(len(same)) - (len(same) - 1) / 2
    placed: list[np.ndarray] = []
    for j in _plan_order(labels.waypoints, rows):
        c, speed = int(labels.commands[j]), float(labels.speeds[j])
        colour = colormaps[SHADES[c]](0.4 + 0.55 * min(speed / v_max, 1.0))
        wp = np.vstack([[0.0, 0.0], labels.waypoints[j]])
        path = side_by_side(np.stack([-wp[:, 1], wp[:, 0]], axis=1), rank[j], gap)
        bev.plot(path[:, 0], path[:, 1], "-o", lw=1.2, ms=2.2, alpha=0.9, color=colour, markevery=slice(1, None))
        if all(np.linalg.norm(path[-1] - p) >= _LABEL_GAP_M for p in placed):
            bev.annotate(f"{speed:.0f}", path[-1], xytext=(3, 2), textcoords="offset points", fontsize=6,
                         color=colour)
            placed.append(path[-1])


def _bev_limits(bev, labels: PseudoLabels, frame: int) -> float:
    """Equal-aspect axes around the frame's plans and the ego, at least 3 m to each side;
    returns the larger extent (m)."""
    wp = labels.waypoints[labels.frames == frame].reshape(-1, 2)
    side = max(3.0, float(np.abs(wp[:, 1]).max()) * 1.15 + 0.5)
    top = max(3.0, float(wp[:, 0].max()) * 1.08 + 0.5)
    bev.set(xlim=(-side, side), ylim=(-1.0, top), aspect="equal")
    return max(2 * side, top + 1.0)


def plot_whatif(frames: Store, labels: PseudoLabels, path: str | Path, n: int = 3) -> str:
    """PNG with one row per picked frame: the image, then every query's plan on BEV axes; one
    legend for the figure, below the panels."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    picked = pick_frames(labels, n)
    v_max = max(float(labels.speeds.max()), 1.0) if len(labels) else 1.0
    fig = Figure(figsize=(8, 3 * len(picked) + 0.8), dpi=100)
    grid = fig.add_gridspec(len(picked), 2, width_ratios=[1.5, 1])
    for i, frame in enumerate(picked):
        image_ax, bev = fig.add_subplot(grid[i, 0]), fig.add_subplot(grid[i, 1])
        image_ax.imshow(frames.image(frame))
        image_ax.set_axis_off()
        image_ax.set_title(f"web frame {frame}", fontsize=9)
        span = _bev_limits(bev, labels, frame)
        draw_plans(bev, labels, frame, v_max, gap=span / 120)
        bev.plot(0, 0, "k^", ms=7, zorder=4)
        bev.set_xlabel("lateral (m, left <)", fontsize=8)
        bev.set_ylabel("forward (m)", fontsize=8)
        bev.tick_params(labelsize=7)
        bev.grid(alpha=0.3)
    handles = [Line2D([], [], color=COLOURS[k], lw=2, label=name) for k, name in enumerate(COMMANDS)]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False,
               title="command; darker = faster query (m/s at the plan's end); plans of one command drawn side by side", title_fontsize=8)
    fig.suptitle("What-if pseudo-labels: the teacher's plan per (speed, command) query", fontsize=10)
    fig.tight_layout(rect=(0, 0.8 / fig.get_figheight(), 1, 0.97))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return str(path)
