"""LBC's low-level controller: predicted waypoints -> (steer, accel) for the bicycle model.

Target speed is the mean spacing of consecutive predicted waypoints over their time step.
Steering aims at the plan's point `aim[command]` seconds ahead (interpolated between the
waypoints; LBC picks a waypoint index per command), nearer for turns, where the plan bends
quickly: 0.5 s vs 0.75 s for forward, tuned on the expert's plans with and without noise.
The aim point is first moved onto a circle fitted through the ego origin and the waypoints
(which smooths a noisy plan); the steering angle whose bicycle-model arc reaches it is the
steering PID's input (kp = 1 alone tracks the arc exactly; the default kp = 1.4 steers 40 %
harder, since a learned plan under-bends turns: issue 13, a Town 1 planner on Town 2 day_clear
routes 0-9 went from 0 to 5/10 and 2/10 successes (two checkpoints), while the expert's
centre-line plan stays at 10/10). A target speed below
`brake_speed` brakes and centres the wheel, as LBC's agent does. Waypoints are in the ego
frame: x forward, y left, metres.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from selfd.data.schema import DT, EGO_LENGTH, FORWARD, LEFT, RIGHT
from selfd.errors import SelfdError

STRAIGHT_RADIUS = 1e4  # metres: a fitted circle larger than this is a straight line


class ControllerError(SelfdError):
    """Bad waypoints, command or gains handed to the controller."""


@dataclass(frozen=True)
class PIDGains:
    kp: float
    ki: float = 0.0  # per second (integral over the last `window` steps)
    kd: float = 0.0  # seconds


@dataclass(frozen=True)
class ControllerConfig:
    waypoint_dt: float = DT  # seconds between predicted waypoints
    control_dt: float = 0.1  # seconds between controller steps (the simulator's step)
    speed_pid: PIDGains = field(default_factory=lambda: PIDGains(1.2, 0.3, 0.0))  # m/s error -> m/s^2
    steer_pid: PIDGains = field(default_factory=lambda: PIDGains(1.4, 0.0, 0.02))  # rad -> rad
    window: int = 20  # steps of error history the integral term sums (LBC's anti wind-up)
    aim: tuple[float, float, float] = (0.5, 0.75, 0.5)  # seconds ahead on the plan aimed at, LEFT/FORWARD/RIGHT
    brake_speed: float = 0.5  # m/s: a plan slower than this brakes
    brake_accel: float = 6.0  # m/s^2 deceleration when braking
    max_speed: float = 14.0  # m/s: target speeds are capped here
    max_accel: float = 3.0
    max_decel: float = 6.0
    wheelbase: float = 0.6 * EGO_LENGTH  # the ego's, as TrafficWorld models it
    max_steer: float = 0.6  # radians

    def __post_init__(self):
        gains = (*vars(self.speed_pid).values(), *vars(self.steer_pid).values())
        positive = (self.waypoint_dt, self.control_dt, self.window, self.brake_accel, self.max_speed,
                    self.max_accel, self.max_decel, self.wheelbase, self.max_steer)
        if min(gains) < 0 or min(positive) <= 0 or self.brake_speed < 0 or min(self.aim) < 0:
            raise ControllerError(f"ControllerConfig: gains must be >= 0, aim indices >= 0, limits > 0; "
                                  f"got {self}")


class PID:
    """PID on an error signal; the integral covers only the last `window` steps."""

    def __init__(self, gains: PIDGains, dt: float, window: int):
        self.gains, self.dt = gains, dt
        self.errors: deque[float] = deque(maxlen=window)

    def reset(self) -> None:
        self.errors.clear()

    def step(self, error: float) -> float:
        last = self.errors[-1] if self.errors else error
        self.errors.append(error)
        g = self.gains
        return g.kp * error + g.ki * sum(self.errors) * self.dt + g.kd * (error - last) / self.dt


def _from_origin(waypoints: np.ndarray) -> np.ndarray:
    """The plan with the ego origin before its first waypoint, (K + 1, 2)."""
    return np.concatenate([np.zeros((1, 2)), waypoints])


def target_speed(waypoints: np.ndarray, dt: float) -> float:
    """Mean spacing of consecutive waypoints over their time step (the origin leads a
    single waypoint). Spacing between predicted points does not change as the ego moves
    along a plan, so a plan kept for several steps keeps its speed."""
    steps = np.diff(waypoints if len(waypoints) > 1 else _from_origin(waypoints), axis=0)
    return float(np.sqrt((steps * steps).sum(1)).mean() / dt)  # np.linalg.norm(axis=1), without its overhead


def fit_circle(points: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Least-squares circle (Kasa fit) through (N, 2) points: centre and radius; None when
    the points are (nearly) collinear."""
    a = np.ones((len(points), 3))
    a[:, :2] = 2 * points
    b = (points ** 2).sum(1)
    sol, _, rank, _ = np.linalg.lstsq(a, b, rcond=None)
    if rank < 3:
        return None
    centre = sol[:2]
    radius = float(np.sqrt(max(sol[2] + centre @ centre, 0.0)))
    return (centre, radius) if 0 < radius < STRAIGHT_RADIUS else None


def _clip(x: float, lo: float, hi: float) -> float:
    """np.clip for one number, without its overhead (lo <= hi)."""
    return min(max(x, lo), hi)


def plan_point(waypoints: np.ndarray, t: float, dt: float) -> np.ndarray:
    """The plan's point t seconds ahead: linear between the origin and waypoints k * dt."""
    pts = _from_origin(waypoints)
    u = _clip(t / dt, 0.0, float(len(waypoints)))
    i = min(int(u), len(waypoints) - 1)
    return pts[i] + (u - i) * (pts[i + 1] - pts[i])


def arc_aim(waypoints: np.ndarray, aim: np.ndarray) -> np.ndarray:
    """The aim point moved onto the circle fitted through the origin and the waypoints."""
    circle = fit_circle(_from_origin(waypoints))
    if circle is None:
        return aim
    centre, radius = circle
    d = aim - centre
    n = np.sqrt(d @ d)  # np.linalg.norm, without its overhead
    return aim if n < 1e-9 else centre + radius * d / n


def pursuit_steer(aim: np.ndarray, wheelbase: float) -> float:
    """Steering angle whose bicycle-model arc passes through aim. The model turns about the
    vehicle centre, whose velocity leads the heading by the slip angle beta = atan(tan(steer) / 2);
    the arc is tangent to that velocity: sin(alpha - beta) = (distance / wheelbase) sin(beta)."""
    distance = float(np.hypot(*aim))
    if distance < 1e-3:
        return 0.0
    alpha = np.arctan2(aim[1], aim[0])
    tan_beta = np.sin(alpha) / max(distance / wheelbase + np.cos(alpha), 1e-3)
    return float(np.arctan(2.0 * tan_beta))


class Controller:
    """Stateful (PID history): call reset() at the start of each episode."""

    def __init__(self, cfg: ControllerConfig | None = None):
        self.cfg = cfg or ControllerConfig()
        c = self.cfg
        self.speed_pid = PID(c.speed_pid, c.control_dt, c.window)
        self.steer_pid = PID(c.steer_pid, c.control_dt, c.window)
        self.target = 0.0  # last target speed, for logging

    def reset(self) -> None:
        self.speed_pid.reset()
        self.steer_pid.reset()
        self.target = 0.0

    def step(self, waypoints: np.ndarray, speed: float, command: int) -> tuple[float, float]:
        """(steer rad, + = left; accel m/s^2) from a plan (K, 2), the speed (m/s) and command."""
        c = self.cfg
        wp = np.asarray(waypoints, np.float64)
        if wp.ndim != 2 or wp.shape[1] != 2 or not len(wp) or not np.isfinite(wp).all():
            raise ControllerError(f"controller: waypoints must be a finite (K, 2) array, got shape {wp.shape}")
        if command not in (LEFT, FORWARD, RIGHT):
            raise ControllerError(f"controller: command must be 0, 1 or 2, got {command!r}")
        self.target = min(target_speed(wp, c.waypoint_dt), c.max_speed)
        if self.target < c.brake_speed:
            self.speed_pid.reset()  # no wind-up while standing
            self.steer_pid.reset()
            return 0.0, -c.brake_accel
        accel = float(_clip(self.speed_pid.step(self.target - speed), -c.max_decel, c.max_accel))
        aim = arc_aim(wp, plan_point(wp, c.aim[command], c.waypoint_dt))
        steer = self.steer_pid.step(pursuit_steer(aim, c.wheelbase))
        return float(_clip(steer, -c.max_steer, c.max_steer)), accel
