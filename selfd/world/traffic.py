"""The expert driver and traffic: a kinematic bicycle model, pure pursuit on the route path,
a per-driver speed profile (cruise, slower through turns and curves, braking in time),
car following (IDM) and one-vehicle-at-a-time intersections so nobody crashes.

`TrafficWorld` steps the ego (index 0) and N moving vehicles; the ego is driven by the
expert or, for closed-loop evaluation, by external (steer, accel) controls.
"""
from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, replace
from functools import partial

import numpy as np
from tqdm import tqdm

from selfd.data.schema import EGO_LENGTH, EGO_WIDTH, FORWARD
from selfd.errors import SelfdError
from selfd.world.routes import DS, LaneGraph, Path, nearest_samples
from selfd.world.town import CAR_PAINT, Town

HORIZON = 120.0  # metres of route kept planned ahead of each vehicle
LOOK = 3 * np.arange(1, 41)  # obstacle look-ahead path samples: every 1.5 m up to 60 m
AHEAD = LOOK * DS  # their distances ahead, metres
LOOK_SLICE = int(LOOK[0]), int(LOOK[1] - LOOK[0]), int(LOOK[-1])  # first, stride, last
AXIS = np.linspace(-0.5, 0.5, 5)  # stations along a box's length (in lengths) that _axis_points places
MARGIN = 0.4  # lateral clearance, metres, below which a vehicle counts as in the way
B_MAX = 8.0  # emergency braking, m/s^2
MAX_STEER = 0.6  # radians


class TrafficError(SelfdError):
    """A bad driver profile or a town the traffic cannot be placed in."""


@dataclass(frozen=True)
class DriverProfile:
    cruise: float = 10.0  # m/s
    turn_speed: float = 4.5  # m/s through left/right turns
    max_accel: float = 2.0
    max_decel: float = 3.0  # comfortable braking the speed profile plans with
    headway: float = 1.5  # seconds to the lead vehicle
    min_gap: float = 2.0  # metres to the lead vehicle when stopped
    lat_accel: float = 2.0  # m/s^2 allowed in curves
    variation: float = 0.1  # per-vehicle relative spread of the above

    def __post_init__(self):
        values = (self.cruise, self.turn_speed, self.max_accel, self.max_decel, self.lat_accel)
        if min(values) <= 0 or self.headway < 0 or self.min_gap < 0 or not 0 <= self.variation < 0.5:
            raise TrafficError("DriverProfile: speeds and accelerations must be > 0, headway and min_gap "
                               f">= 0, variation in [0, 0.5); got {self}")

    def sample(self, rng: np.random.Generator) -> "DriverProfile":
        """This profile with each value scaled by a random factor in 1 +- variation."""
        f = 1 + self.variation * rng.uniform(-1, 1, 6)
        return replace(self, cruise=self.cruise * f[0], turn_speed=self.turn_speed * f[1],
                       max_accel=self.max_accel * f[2], max_decel=self.max_decel * f[3],
                       headway=self.headway * f[4], lat_accel=self.lat_accel * f[5], variation=0.0)


def step(state: np.ndarray, steer, accel, dt: float, wheelbase) -> np.ndarray:
    """Kinematic bicycle model about the centre (x, y, yaw, speed) (..., 4); no reversing."""
    state = np.asarray(state, np.float64)
    x, y, yaw, v = state[..., 0], state[..., 1], state[..., 2], state[..., 3]
    beta = np.arctan(0.5 * np.tan(np.clip(steer, -MAX_STEER, MAX_STEER)))
    yaw_new = yaw + v / (0.5 * np.asarray(wheelbase)) * np.sin(beta) * dt
    out = [x + v * np.cos(yaw + beta) * dt, y + v * np.sin(yaw + beta) * dt,
           (yaw_new + np.pi) % (2 * np.pi) - np.pi, np.maximum(v + np.asarray(accel) * dt, 0.0)]
    return np.stack(out, -1)


def box_corners(boxes: np.ndarray) -> np.ndarray:
    """(..., 5) boxes x, y, yaw, length, width -> (..., 4, 2) corners."""
    b = np.asarray(boxes, np.float64)
    t = np.stack([np.cos(b[..., 2]), np.sin(b[..., 2])], -1)
    n = np.stack([-t[..., 1], t[..., 0]], -1)
    a, w = t * b[..., 3:4] / 2, n * b[..., 4:5] / 2
    c = b[..., None, :2]
    return c + np.stack([-a - w, a - w, a + w, -a + w], -2)


def boxes_overlap(box: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Whether box (5,) overlaps each of others (N, 5): separating-axis test."""
    ca, cb = box_corners(box)[None], box_corners(others)
    axes = np.concatenate([np.broadcast_to(ca[:, 1:3] - ca[:, 0:2], cb[:, 1:3].shape),
                           cb[:, 1:3] - cb[:, 0:2]], 1)  # (N, 4, 2) edge directions
    pa, pb = np.einsum("nak,nck->nac", axes, np.broadcast_to(ca, cb.shape)), np.einsum("nak,nck->nac", axes, cb)
    apart = (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))
    return ~apart.any(-1)


@dataclass
class Episode:
    t: np.ndarray  # (T,) seconds
    ego: np.ndarray  # (T, 4) x, y, yaw, speed
    command: np.ndarray  # (T,) int8 route command in force
    others: np.ndarray  # (T, N, 5) moving vehicles x, y, yaw, length, width
    others_height: np.ndarray  # (N,) metres, for the renderer
    others_color: np.ndarray  # (N, 3) uint8 RGB body colour


class _Driver:
    """One expert-driven vehicle: its route path (from `start_s` metres along directed edge
    `edge`), its driver profile, its progress s along the path and the speed it plans at each
    path sample."""

    def __init__(self, lanes: LaneGraph, edge: int, start_s: float, profile: DriverProfile, length: float,
                 width: float, route: list[int] | None):
        self.path, self.profile, self.length, self.width = Path(lanes, edge, start_s), profile, length, width
        self.s, self.held, self.final, self.planned_speed = 0.0, [], False, None
        self.checked_s, self.block_s = 0.0, None
        self.route_left = None if route is None else list(route[1:])  # edges not yet in the path

    def project(self, x: float, y: float) -> float:
        """Move s to the path point nearest (x, y); return the signed lateral offset (+left)."""
        p, lat, last = self.path, 0.0, len(self.path.xy) - 2
        xy, tangent, s0, end = p.xy, p.tangent, p.s0, p.end_s
        for _ in range(3):  # scalar code: this runs for every vehicle at every step
            i = min(max(int((self.s - s0) / DS), 0), last)
            ax, ay, tx, ty = xy.item(i, 0), xy.item(i, 1), tangent.item(i, 0), tangent.item(i, 1)
            along = (x - ax) * tx + (y - ay) * ty
            self.s = min(max(s0 + i * DS + along, s0), end)
            lat = (y - ay) * tx - (x - ax) * ty
            if 0.0 <= along < DS or (i == 0 and along < 0) or (i == last and along > 0):
                break
        return lat

    def plan(self, lanes: LaneGraph, rng: np.random.Generator, parked: np.ndarray) -> None:
        """Keep HORIZON metres of route ahead; recompute the speed profile when it grows."""
        grew = self.planned_speed is None
        while self.route_left:  # a given route is planned whole
            self.path.extend(self.route_left.pop(0))
        self.final = self.route_left is not None
        while self.path.end_s - self.s < HORIZON and not self.final:
            self.path.extend(int(rng.choice(lanes.options(self.path.edges[-1]))))
            grew = True
        if grew:
            self.path.trim(self.s - 30.0)
            self.planned_speed = self._speed_profile(parked)

    def _speed_profile(self, parked: np.ndarray) -> np.ndarray:
        p, profile = self.path, self.profile
        v = np.minimum(profile.cruise, np.sqrt(profile.lat_accel / np.maximum(np.abs(p.curvature), 1e-6)))
        for m in p.maneuvers:
            if m.command != FORWARD:
                turn = slice(p.index(m.s_entry), p.index(m.s_exit) + 1)
                v[turn] = np.minimum(v[turn], profile.turn_speed)
        blocked = self._blocked(parked)
        if blocked is not None:  # stop behind a parked car in the lane instead of hitting it
            v[max(p.index(blocked - self.length / 2 - profile.min_gap), 0):] = 0.0
        if self.final:
            v[-1] = 0.0
        s = DS * np.arange(len(v))
        q = np.minimum.accumulate((v ** 2 + 2 * profile.max_decel * s)[::-1])[::-1]
        return np.sqrt(np.maximum(q - 2 * profile.max_decel * s, 0.0))

    def _blocked(self, parked: np.ndarray) -> float | None:
        """Arc length of the first path sample whose footprint would touch a parked car, if
        any; samples are checked once, as the path grows."""
        p = self.path
        if self.block_s is None and self.checked_s < p.end_s:
            xy = p.xy[p.index(self.checked_s):]
            near = parked[np.all((parked[:, :2] > xy.min(0) - 6) & (parked[:, :2] < xy.max(0) + 6), 1)]
            if len(near):
                q = _axis_points(near).reshape(-1, 2)
                d2 = (xy[:, 0, None] - q[:, 0]) ** 2 + (xy[:, 1, None] - q[:, 1]) ** 2
                thr = np.repeat((self.width + near[:, 4]) / 2 + MARGIN, 5) ** 2
                hit = np.flatnonzero((d2 < thr).any(1))
                self.block_s = self.checked_s + DS * hit[0] if len(hit) else None
            self.checked_s = p.end_s
        return self.block_s


def _axis_points(boxes: np.ndarray) -> np.ndarray:
    """(N, 5) boxes -> (N, 5, 2) points spaced along each box's length axis."""
    t = np.column_stack([np.cos(boxes[:, 2]), np.sin(boxes[:, 2])])
    return boxes[:, None, :2] + AXIS[None, :, None] * boxes[:, 3, None, None] * t[:, None]


def _pairs_within(pts: np.ndarray, q: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (i, j), i != j, where the bounding boxes of vehicle i's look-ahead points (n, L, 2)
    and vehicle j's axis points (n, 5, 2) come within `reach`: farther ones cannot hit, and
    leaving them out saves most of the distance computation among a town's traffic."""
    # coordinates first, contiguous: numpy reduces (n, L, 2) over L several times slower
    p, b = (np.ascontiguousarray(a.transpose(2, 0, 1)) for a in (pts, q))
    lo, hi = p.min(2) - reach, p.max(2) + reach  # (2, n)
    near = ((lo[..., None] < b.max(2)[:, None]) & (b.min(2)[:, None] < hi[..., None])).all(0)
    np.fill_diagonal(near, False)
    return np.nonzero(near)


class TrafficWorld:
    """The ego (index 0) and moving traffic in a town, stepped every dt seconds."""

    def __init__(self, town: Town, profile: DriverProfile, rng: np.random.Generator, dt: float = 0.1,
                 lanes: LaneGraph | None = None):
        self.town, self.profile, self.rng, self.dt = town, profile, rng, dt
        self.lanes = lanes or LaneGraph(town)
        p = town.parked
        self.parked = np.column_stack([p.xy, p.yaw, p.size[:, :2]]).astype(np.float64)

    def reset(self, n_traffic: int = 8, route: list[int] | None = None) -> None:
        """Place the ego (on `route`, a list of directed edges ending at the goal, or on an
        endless random route) and up to n_traffic vehicles at least 25 m from each other."""
        self.drivers, self.holders, self.time, self.lateral_error = [], defaultdict(set), 0.0, 0.0
        self._announced = None
        if route is not None:
            self._check_route(route)
        states = []
        for _ in range(200 * (n_traffic + 1)):
            if len(self.drivers) == n_traffic + 1:
                break
            ego = not self.drivers
            edge = route[0] if ego and route else int(self.rng.integers(len(self.lanes)))
            lane = self.lanes.lanes[edge]
            start_s = 0.0 if ego and route else self.rng.uniform(3.0, max((len(lane) - 1) * DS - 3.0, 3.0))
            xy = lane[min(int(start_s / DS), len(lane) - 1)]
            if any(np.hypot(*(xy - st[:2])) < 25.0 for st in states):
                continue
            size = (EGO_LENGTH, EGO_WIDTH) if ego else (self.rng.uniform(4.0, 5.0), self.rng.uniform(1.75, 2.0))
            d = _Driver(self.lanes, edge, start_s, self.profile.sample(self.rng), *size,
                        route if ego else None)
            d.plan(self.lanes, self.rng, self.parked)
            states.append(np.array([*d.path.xy[0], d.path.heading[0], self._start_speed(d)]))
            self.drivers.append(d)
        if not self.drivers:
            raise TrafficError(f"TrafficWorld: could not place the ego in town seed {self.town.config.seed}")
        self.state = np.array(states)
        self.size = np.array([(d.length, d.width) for d in self.drivers])
        self.wheelbase = 0.6 * self.size[:, 0]
        self.height = self.rng.uniform(1.4, 1.9, len(self.drivers))
        self.color = CAR_PAINT[self.rng.integers(len(CAR_PAINT), size=len(self.drivers))]
        of = lambda name: np.array([getattr(d.profile, name) for d in self.drivers])  # noqa: E731
        self.amax, self.bcomf = of("max_accel"), of("max_decel")
        self.headway, self.gap0 = of("headway"), of("min_gap")
        self._announce()

    def _check_route(self, route: list[int]) -> None:
        bad = [a for a, b in zip(route, route[1:]) if b not in self.lanes.options(a)]
        if not route or max(route) >= len(self.lanes) or min(route) < 0 or bad:
            raise TrafficError(f"TrafficWorld: route {route} is not a chain of directed edges of town "
                               f"seed {self.town.config.seed} without U-turns")

    @staticmethod
    def _start_speed(d: _Driver) -> float:
        """The profile speed, but slow enough to stop before the first intersection."""
        entry = d.path.maneuvers[0].s_entry if d.path.maneuvers else np.inf
        room = max(entry - d.s - d.length / 2 - 3.0, 0.0)
        return float(min(d.planned_speed[0], np.sqrt(2 * d.profile.max_decel * room)))

    # ---- what the ego sees ----

    @property
    def ego(self) -> np.ndarray:
        return self.state[0].copy()

    @property
    def others(self) -> np.ndarray:
        """(N, 5) moving vehicles: x, y, yaw, length, width."""
        return np.column_stack([self.state[1:, :3], self.size[1:]])

    def _announce(self) -> None:
        """Command = the next intersection's maneuver from when the ego first comes within
        max(12 m, 3 s) of its entry until it leaves it (held while braking), else FORWARD."""
        d, v = self.drivers[0], self.state[0, 3]
        m = next((m for m in d.path.maneuvers if m.s_exit >= d.s), None)
        if m is not None and m != self._announced and m.s_entry - d.s <= max(12.0, 3.0 * v):
            self._announced = m
        a = self._announced
        self.command = a.command if a is not None and a.s_exit >= d.s else FORWARD

    @property
    def goal(self) -> np.ndarray | None:
        """End of the ego's given route; None on an endless random route."""
        d = self.drivers[0]
        return d.path.xy[-1].copy() if d.final else None

    @property
    def progress(self) -> tuple[float, float]:
        """Metres the ego has come along its route, and the route's length (inf if endless)."""
        d = self.drivers[0]
        return d.s, d.path.end_s if d.final else np.inf

    def route_ahead(self, length: float = 50.0) -> np.ndarray:
        """The ego's route centre line from its position, length metres on, (M, 2)."""
        d = self.drivers[0]
        return d.path.xy[d.path.index(d.s):d.path.index(d.s + length) + 1].copy()

    def ego_box(self) -> np.ndarray:
        return np.concatenate([self.state[0, :3], self.size[0]])

    def ego_collides(self) -> bool:
        """Whether the ego box overlaps a moving or parked vehicle."""
        boxes = np.concatenate([self.others, self.parked])
        near = boxes[np.hypot(*(boxes[:, :2] - self.state[0, :2]).T) < 10.0]
        return bool(len(near) and boxes_overlap(self.ego_box(), near).any())

    # ---- stepping ----

    def step(self, ego_controls: tuple[float, float] | None = None) -> None:
        """Advance dt: every vehicle by the expert; the ego by (steer, accel) if given."""
        x = self.state
        pts, ahead, target, v_target = self._look_ahead()
        gap, v_lead = self._leads(pts, ahead)
        for i, d in enumerate(self.drivers):
            gap[i], v_lead[i] = self._junction(i, d, gap[i], v_lead[i], i == 0 and ego_controls is not None)
        accel = self._accel(v_target, gap, v_lead)
        steer = self._pursuit(target)
        if ego_controls is not None:
            steer[0], accel[0] = ego_controls
        self.state = step(x, steer, accel, self.dt, self.wheelbase)
        self.time += self.dt
        for i, d in enumerate(self.drivers):
            lat = d.project(self.state[i, 0], self.state[i, 1])
            if i == 0:
                self.lateral_error = lat  # the ego's offset from its route, + = left
            d.plan(self.lanes, self.rng, self.parked)
        self._announce()

    def _look_ahead(self):
        """Per vehicle: its path samples ahead and their distances, the pure-pursuit target
        and the speed profile's target a little ahead (to make up for the controller's lag)."""
        n, (first, stride, last) = len(self.drivers), LOOK_SLICE
        pts, ahead = np.empty((n, len(LOOK), 2)), np.tile(AHEAD, (n, 1))
        target, v_target = np.empty((n, 2)), np.empty(n)
        paths, s, v = [d.path for d in self.drivers], np.array([d.s for d in self.drivers]), self.state[:, 3]
        at = partial(nearest_samples, np.array([p.s0 for p in paths]), np.array([len(p.xy) for p in paths]))
        here, aim, speed_at = at(s), at(s + np.minimum(np.maximum(3.0 + 0.5 * v, 4.0), 10.0)), at(s + 0.5 * v + 0.5)
        for i, (d, p, i0) in enumerate(zip(self.drivers, paths, here)):
            win = p.xy[i0 + first:i0 + last + 1:stride]  # a view; padded at a route's end
            m = len(win)
            pts[i, :m] = win
            if m < len(LOOK):
                pts[i, m:], ahead[i, m:] = p.xy[-1], (len(p.xy) - 1 - i0) * DS
            target[i], v_target[i] = p.xy[aim[i]], d.planned_speed[speed_at[i]]
        return pts, ahead, target, v_target

    def _leads(self, pts: np.ndarray, ahead: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per vehicle: free distance from its front to the nearest vehicle on its path, and
        that vehicle's speed along its heading."""
        x, (length, width), n = self.state, self.size.T, len(self.state)
        q = _axis_points(np.column_stack([x[:, :3], self.size]))  # (n, 5, 2)
        thr = ((width[:, None] + width[None]) / 2 + MARGIN) ** 2
        i, j = _pairs_within(pts, q, np.sqrt(thr.max()) + 1.0)  # the pairs that can hit
        s_hit = np.full((n, n), np.inf)
        pi, qj = pts[i, :, None], q[j, None]  # (pairs, look, 1, 2), (pairs, 1, 5, 2)
        d2 = (pi[..., 0] - qj[..., 0]) ** 2 + (pi[..., 1] - qj[..., 1]) ** 2  # (pairs, look, 5)
        k = d2.argmin(1)  # (pairs, 5): the look-ahead sample nearest each axis point
        dmin = d2[np.arange(len(k))[:, None], k, np.arange(len(AXIS))]  # (take_along_axis is 4x slower)
        hit = np.where(dmin < thr[i, j, None], ahead[i[:, None], k], np.inf)
        s_hit[i, j] = hit.min(-1)
        j = s_hit.argmin(1)
        gap = s_hit[np.arange(n), j] - length / 2
        return gap, x[j, 3] * np.maximum(np.cos(x[j, 2] - x[:, 2]), 0.0)

    def _junction(self, i: int, d: _Driver, gap: float, v_lead: float, force: bool) -> tuple[float, float]:
        """One vehicle at a time per intersection: take it when it is free and the exit has
        room, else treat its entry as a stop line. Release it once the rear has left."""
        rear = d.s - d.length / 2
        for m in [m for m in d.held if rear > m.s_exit]:
            d.held.remove(m)
            self.holders[m.node].discard(i)
        m = next((m for m in d.path.maneuvers if m.s_exit > rear and m not in d.held), None)
        v = self.state[i, 3]
        if m is None or (dist := m.s_entry - d.s - d.length / 2) > v * v / (2 * d.profile.max_decel) + 10.0:
            return gap, v_lead
        room = m.s_exit - d.s + d.length / 2 + 1.0
        # an externally driven ego takes the junction, unless it queues behind someone waiting for it
        if (force and gap >= dist) or dist < -1.0 or (self.holders[m.node] <= {i} and gap > room):
            d.held.append(m)
            self.holders[m.node].add(i)
            return gap, v_lead
        return (dist, 0.0) if dist < gap else (gap, v_lead)

    def _accel(self, v_target: np.ndarray, gap: np.ndarray, v_lead: np.ndarray) -> np.ndarray:
        v = self.state[:, 3]
        free = np.clip(1.5 * (v_target - v), -B_MAX, self.amax)
        closing = v * (v - v_lead) / (2 * np.sqrt(self.amax * self.bcomf))
        s_star = self.gap0 + np.maximum(v * self.headway + closing, 0)  # IDM's desired gap
        follow = self.amax * (1 - (s_star / np.maximum(gap, 0.1)) ** 2)
        return np.clip(np.minimum(free, follow), -B_MAX, self.amax)

    def _pursuit(self, target: np.ndarray) -> np.ndarray:
        """Pure pursuit from the rear axle to the look-ahead point."""
        x, y, yaw = self.state[:, :3].T
        c, s = np.cos(yaw), np.sin(yaw)
        rx, ry = x - 0.5 * self.wheelbase * c, y - 0.5 * self.wheelbase * s
        dx, dy = target[:, 0] - rx, target[:, 1] - ry
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        ld2 = np.maximum(lx ** 2 + ly ** 2, 1.0)
        return np.clip(np.arctan(2 * self.wheelbase * ly / ld2), -MAX_STEER, MAX_STEER)


def simulate(town: Town, profile: DriverProfile, duration_s: float, n_traffic: int,
             rng: np.random.Generator, dt: float = 0.1, start_at_rest: bool = False) -> Episode:
    """The expert ego on an endless random route among n_traffic expert vehicles (fewer if the
    town has no room for them 25 m apart), from its cruise speed or, start_at_rest, standing."""
    world = TrafficWorld(town, profile, rng, dt)
    world.reset(n_traffic)
    if start_at_rest:
        world.state[0, 3] = 0.0
    steps = int(round(duration_s / dt))
    n = len(world.drivers) - 1
    ego, command, others = np.empty((steps, 4)), np.empty(steps, np.int8), np.empty((steps, n, 5), np.float32)
    for k in tqdm(range(steps), desc="simulate", disable=None, leave=False):
        ego[k], command[k], others[k] = world.state[0], world.command, world.others
        world.step()
    return Episode(dt * np.arange(steps), ego, command, others, world.height[1:], world.color[1:])
