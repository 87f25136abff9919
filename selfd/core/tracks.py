"""Ego pose tracks and the label horizon: what the real-data adapters label from (their poses)
and VO labels from (its estimated poses), the same way (docs/ARCHITECTURE.md, Layers).

Poses are interpolated linearly in time, yaw by unwrapped-angle interpolation; speed is the
distance between the poses at t -/+ SPEED_HALF_WINDOW (clipped to the track) over the time.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from selfd.core.schema import DT, K
from selfd.errors import SelfdError

SPEED_HALF_WINDOW = 0.25  # seconds each side for speed from pose differences
TIME_EPS = 1e-3  # seconds of slack when checking that poses cover a horizon


@dataclass(frozen=True)
class Horizon:
    """The label configuration: K waypoints dt apart, the command threshold on the final y."""

    k: int = K
    dt: float = DT
    command_threshold: float = 2.0


class PoseTrack:
    """Ego poses (x, y, yaw) in a world frame over time (seconds), interpolated between samples."""

    def __init__(self, t, xy, yaw, source: str):
        t, xy, yaw = (np.asarray(a, dtype=np.float64) for a in (t, xy, yaw))
        bad = ~(np.isfinite(t) & np.isfinite(xy).all(-1) & np.isfinite(yaw))
        if bad.any():
            raise SelfdError(f"{source}: NaN or missing ego pose at t = {float(t[bad][0]):.6f} s")
        t, first = np.unique(t, return_index=True)  # sorted, duplicate timestamps dropped
        self.t, self.xy, self.yaw = t, xy[first], np.unwrap(yaw[first])
        self.source = source

    def covers(self, t0: float, t1: float) -> bool:
        return len(self.t) > 1 and t0 >= self.t[0] - TIME_EPS and t1 <= self.t[-1] + TIME_EPS

    def at(self, times) -> tuple[np.ndarray, np.ndarray]:
        """Positions (n, 2) and yaws (n,) at `times`, clamped to the track's ends."""
        times = np.atleast_1d(np.asarray(times, dtype=np.float64))
        xy = np.stack([np.interp(times, self.t, self.xy[:, i]) for i in (0, 1)], -1)
        return xy, np.interp(times, self.t, self.yaw)

    def pose(self, t: float) -> tuple[float, float, float]:
        xy, yaw = self.at(t)
        return float(xy[0, 0]), float(xy[0, 1]), float(yaw[0])

    def _window(self, t: float) -> tuple[float, float]:
        return max(t - SPEED_HALF_WINDOW, self.t[0]), min(t + SPEED_HALF_WINDOW, self.t[-1])

    def speed(self, t: float) -> float:
        a, b = self._window(t)
        if b <= a:
            return 0.0
        xy, _ = self.at([a, b])
        return float(np.linalg.norm(xy[1] - xy[0]) / (b - a))

    def yaw_rate(self, t: float) -> float:
        """rad/s over the speed's window, + turns left."""
        a, b = self._window(t)
        if b <= a:
            return 0.0
        _, yaw = self.at([a, b])
        return float((yaw[1] - yaw[0]) / (b - a))
