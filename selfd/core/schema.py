"""The sample: the contract between data sources (world, real adapters) and everything else.

Ego frame everywhere: x forward, y left, z up, metres, origin on the ground under the
ego reference point. Waypoints are future ego positions at t = dt * (1..K).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

LEFT, FORWARD, RIGHT = 0, 1, 2
COMMANDS = ("left", "forward", "right")  # the paper prints these as 1/2/3
K = 5  # waypoints per plan (LBC's horizon)
DT = 0.5  # seconds between waypoints
EGO_LENGTH, EGO_WIDTH = 4.5, 1.9  # metres, the ego box for the collision metric

TIMES_OF_DAY = ("day", "dusk", "night")
WEATHERS = ("clear", "cloudy", "rain")
META_COLUMNS = ("dataset", "split", "scene", "frame", "timestamp", "city",
                "time_of_day", "weather", "labelled")
AGENT_FIELDS = ("x", "y", "yaw", "length", "width")  # one agent box at one future time


@dataclass
class Sample:
    """One front-camera frame with its labels.

    image: uint8 H x W x 3 RGB. waypoints: float32 K x 2 (None when unlabelled).
    agents: float32 K x N x 5 (AGENT_FIELDS) other vehicles' boxes at the waypoint times,
    in the current ego frame; None when the source has none.
    meta: the META_COLUMNS (strings, ints, floats, bool).
    """

    image: np.ndarray
    speed: float
    command: int
    waypoints: np.ndarray | None
    meta: dict = field(default_factory=dict)
    agents: np.ndarray | None = None


def command_from_waypoints(waypoints: np.ndarray, threshold: float = 2.0) -> int:
    """nuScenes planning rule: final lateral offset >= +t left, <= -t right, else forward."""
    y = float(waypoints[-1, 1])
    if y >= threshold:
        return LEFT
    if y <= -threshold:
        return RIGHT
    return FORWARD


def to_ego_frame(points_xy: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """World (x, y) points -> the ego frame of `pose` = (x, y, yaw)."""
    x0, y0, yaw = pose
    c, s = np.cos(yaw), np.sin(yaw)
    d = np.asarray(points_xy, dtype=np.float64) - (x0, y0)
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)
