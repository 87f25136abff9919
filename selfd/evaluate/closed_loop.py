"""Closed-loop driving in the embedded world, scored as NoCrash / Roach score it.

Each simulator step (0.1 s): render the ego camera (the town's ground and boxes painted for
the appearance, street lights, moving traffic as boxes) -> policy(image, speed, command) ->
K waypoints -> LBC's PID controller -> (steer, accel) -> TrafficWorld.step with the other,
expert-driven traffic. A policy slower than the simulator keeps its last plan (re-expressed
in the current ego frame) between calls. The ego starts at rest at the route's start.

An episode ends on the first of: goal reached (within goal_radius of the route's end), a
collision (with a moving car, a parked car or the layout: buildings, trees, poles), the
timeout (route length / timeout_speed + timeout_slack), leaving the route by more than
max_route_deviation, or (optional) standing still for max_stopped_s. Success = goal reached
with no collision; route completion = % of the route's length covered; collisions per 10 km
count collision events (contact onsets), not frames, over the distance driven.

Lockstep batches: run_episodes advances many episodes (routes x weathers) together, one
simulator step at a time, so the policy sees one batch of images per step (a planner's
batched inference is several times its batch-1 rate). Each episode keeps its own world,
traffic and noise streams, so its result does not depend on what it is batched with, up to
the policy itself (a planner's convolutions round a sample's output differently in another
batch size: ~1e-7 m).
"""
from __future__ import annotations

import copy
import time
from collections import Counter
from dataclasses import dataclass, field, fields, replace
from typing import Callable, Sequence

import numpy as np

from selfd.core.camera import Camera
from selfd.core.input_size import check_input_size, input_size
from selfd.data.schema import DT, K, to_ego_frame
from selfd.errors import SelfdError
from selfd.evaluate.controller import Controller, ControllerConfig
from selfd.evaluate.strata import LANE_HALF, LEAD_RANGE, MOVING
from selfd.world.appearance import Appearance, paint_boxes
from selfd.world.render import Renderer
from selfd.world.routes import arc_length, resample
from selfd.world.scene import VEHICLE, Boxes
from selfd.world.town import Town
from selfd.world.traffic import DriverProfile, TrafficWorld, boxes_overlap

Policy = Callable[[np.ndarray, float, int], np.ndarray]  # (image HxWx3 uint8, speed, command) -> (K, 2)
# A policy may also have batch(images (B, H, W, 3), speeds (B,), commands (B,)) -> (B, K, 2)
Observer = Callable[[np.ndarray, np.ndarray, float, int], None]  # (image, waypoints, speed, command)
OUTCOMES = ("success", "collision", "timeout", "off_route", "stuck")
# how an episode failed: the collision by what the ego hit (moving vehicle, parked car, layout:
# buildings, trees and poles beside the road, i.e. leaving the road), else the outcome
FAILURES = ("collision_vehicle", "collision_parked", "collision_layout", "off_route", "timeout", "stuck")
SITUATIONS = ("junction", "lead", "straight")  # where the ego is each step (situation())
SITUATION_TEXT = {"junction": "at a junction", "lead": "behind a lead", "straight": "on a free road", "": "?"}
JUNCTION_AHEAD = 10.0  # m before an intersection's entry that count as at it (approaching it)
ROUTE_STEP = 0.5  # metres between the monitor's route samples


class ClosedLoopError(SelfdError):
    """A bad closed-loop configuration, route or policy output."""


@dataclass(frozen=True)
class ClosedLoopConfig:
    dt: float = 0.1  # simulator step, seconds
    policy_hz: float = 10.0  # policy calls per second (10 = every step)
    goal_radius: float = 5.0
    timeout_speed: float = 2.0  # m/s
    timeout_slack: float = 30.0  # s
    max_route_deviation: float = 15.0  # m
    end_on_collision: bool = True  # NoCrash; False keeps driving and counts every event (Roach)
    max_stopped_s: float | None = None  # end as "stuck" after standing this long (saves time)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    traffic: DriverProfile = field(default_factory=DriverProfile)

    def __post_init__(self):
        every = 1.0 / (self.policy_hz * self.dt) if self.policy_hz > 0 and self.dt > 0 else 0.0
        if every < 1 - 1e-6 or abs(every - round(every)) > 1e-6:
            raise ClosedLoopError(f"ClosedLoopConfig: policy_hz={self.policy_hz} must be 1 / (n * dt) "
                                  f"for a whole n >= 1 with dt={self.dt}")
        if min(self.goal_radius, self.timeout_speed, self.max_route_deviation) <= 0 or self.timeout_slack < 0:
            raise ClosedLoopError(f"ClosedLoopConfig: radii, speeds and slack must be positive; got {self}")

    @property
    def policy_every(self) -> int:
        return int(round(1.0 / (self.policy_hz * self.dt)))


# ---- scoring (backend-free: the CARLA backend uses it too) ----

def collisions_per_10km(events: int, metres: float) -> float:
    """Collision events per 10 km driven; 0 without events, inf for events without distance."""
    if events == 0:
        return 0.0
    return events / (metres / 1e4) if metres > 0 else float("inf")


class RouteMonitor:
    """Progress, distance, collisions and termination of one episode on a route polyline."""

    def __init__(self, route_xy: np.ndarray, cfg: ClosedLoopConfig):
        route = np.asarray(route_xy, np.float64)
        if route.ndim != 2 or route.shape[1] != 2 or len(route) < 2 or not np.isfinite(route).all():
            raise ClosedLoopError(f"route: need a finite (M >= 2, 2) polyline, got shape {route.shape}")
        s = arc_length(route)
        self.length = float(s[-1])
        if self.length < 1.0:
            raise ClosedLoopError(f"route: {self.length:.2f} m long, need >= 1 m")
        self.route = resample(route, np.append(np.arange(0.0, self.length, ROUTE_STEP), self.length))[0]
        self.cfg, self.timeout = cfg, self.length / cfg.timeout_speed + cfg.timeout_slack
        self.i, self.progress, self.distance, self.time, self.stopped = 0, 0.0, 0.0, 0.0, 0.0
        self.kinds: Counter = Counter()
        self.xy, self.contact, self.outcome = self.route[0], False, None

    def update(self, t: float, xy, speed: float, contact: str | None) -> str | None:
        """Account one step (time since start, ego position and speed, what it touches, if
        anything); return the episode's outcome once it ends, else None."""
        xy = np.asarray(xy, np.float64)
        self.distance += float(np.hypot(*(xy - self.xy)))
        dt, self.xy, self.time = t - self.time, xy, t
        lo, hi = max(self.i - 10, 0), self.i + int(40 / ROUTE_STEP)
        d = np.hypot(*(self.route[lo:hi] - xy).T)
        self.i = lo + int(d.argmin())
        self.progress = max(self.progress, self.i * ROUTE_STEP)
        if contact is not None and not self.contact:
            self.kinds[contact] += 1
        self.contact = contact is not None
        self.stopped = self.stopped + dt if speed < 0.1 else 0.0
        self.outcome = self._outcome(float(d.min()), xy)
        return self.outcome

    def _outcome(self, deviation: float, xy: np.ndarray) -> str | None:
        c, collided = self.cfg, sum(self.kinds.values()) > 0
        if collided and c.end_on_collision:
            return "collision"
        if np.hypot(*(xy - self.route[-1])) < c.goal_radius and self.progress >= self.length - 2 * c.goal_radius:
            self.progress = self.length
            return "collision" if collided else "success"
        if deviation > c.max_route_deviation:
            return "off_route"
        if c.max_stopped_s is not None and self.stopped >= c.max_stopped_s:
            return "stuck"
        return "timeout" if self.time >= self.timeout else None

    def scores(self) -> dict:
        return dict(outcome=self.outcome, success=self.outcome == "success",
                    route_completion=100.0 * min(self.progress / self.length, 1.0), route_length=self.length,
                    distance=self.distance, collisions=sum(self.kinds.values()), duration=self.time,
                    collision_kinds=dict(self.kinds))


def score_trace(route_xy: np.ndarray, t: np.ndarray, xy: np.ndarray, speed: np.ndarray,
                contact: Sequence[str | None], cfg: ClosedLoopConfig | None = None) -> dict:
    """Score a recorded trace (per step: time, position, speed, contact kind or None) as the
    runner would have, up to its first termination (an unfinished trace ends as timeout)."""
    monitor = RouteMonitor(route_xy, cfg or ClosedLoopConfig())
    for k in range(len(t)):
        if monitor.update(float(t[k]), xy[k], float(speed[k]), contact[k]) is not None:
            break
    monitor.outcome = monitor.outcome or "timeout"
    return monitor.scores()


@dataclass
class EpisodeResult:
    outcome: str
    success: bool
    route_completion: float  # percent
    route_length: float  # metres
    distance: float  # metres driven
    collisions: int  # events
    duration: float  # simulated seconds
    collision_kinds: dict = field(default_factory=dict)
    situation: str = ""  # where it ended (SITUATIONS; "" where the backend does not say)
    seconds: dict = field(default_factory=dict)  # simulated seconds per situation
    stopped: dict = field(default_factory=dict)  # of those, seconds standing (speed < MOVING)
    steps: int = 0
    policy_seconds: float = 0.0  # wall time inside the policy
    sim_seconds: float = 0.0  # wall time of everything else (render, control, world, scoring)
    ego: np.ndarray | None = None  # (T, 4) x, y, yaw, speed trace, world frame
    contact: np.ndarray | None = None  # (T,) bool
    route: np.ndarray | None = None  # (M, 2) the route's centre line
    video: str | None = None
    topdown: str | None = None

    @property
    def failure(self) -> str | None:
        """How it failed (FAILURES: a collision by the first thing hit); None on success."""
        if self.success:
            return None
        return f"collision_{next(iter(self.collision_kinds), 'vehicle')}" if self.outcome == "collision" else self.outcome

    def row(self) -> dict:
        """The scalar fields, for tables and tracking."""
        dicts = {"collisions": self.collision_kinds, "seconds": self.seconds, "stopped_s": self.stopped}
        out = {f.name: getattr(self, f.name) for f in fields(self)
               if f.name not in ("ego", "contact", "route", "collision_kinds", "seconds", "stopped")}
        return out | {"failure": self.failure} | {f"{p}_{k}": v for p, d in dicts.items() for k, v in d.items()}


def summarize(results: Sequence[EpisodeResult]) -> dict:
    """Suite metrics: sr (% successful episodes), rc (mean route completion %), coll_per_10km."""
    if not results:
        raise ClosedLoopError("summarize: no episodes")
    metres = float(sum(r.distance for r in results))
    events = int(sum(r.collisions for r in results))
    return dict(sr=100.0 * float(np.mean([r.success for r in results])),
                rc=float(np.mean([r.route_completion for r in results])),
                coll_per_10km=collisions_per_10km(events, metres), collisions=events, km=metres / 1000,
                episodes=len(results), **{o: sum(r.outcome == o for r in results) for o in OUTCOMES},
                **failure_counts(results), **stopping(results))


def failure_counts(results: Sequence[EpisodeResult]) -> dict:
    """Failed episodes by how (the FAILURES not among OUTCOMES: what a collision hit) and by where
    they ended ("failed_<situation>")."""
    failed = [r for r in results if not r.success]
    return ({f: sum(r.failure == f for r in failed) for f in FAILURES if f not in OUTCOMES}
            | {f"failed_{s}": sum(r.situation == s for r in failed) for s in SITUATIONS})


def stopping(results: Sequence[EpisodeResult]) -> dict:
    """"stopped_<situation>": % of the episodes' time in a situation spent standing (pooled over
    episodes; absent where no episode was in it): whether a planner stops where the expert does."""
    out = {}
    for s in SITUATIONS:
        total = sum(r.seconds.get(s, 0.0) for r in results)
        if total > 0:
            out[f"stopped_{s}"] = 100.0 * sum(r.stopped.get(s, 0.0) for r in results) / total
    return out


def situation(world: TrafficWorld) -> str:
    """Where the ego is (SITUATIONS): at a junction (from JUNCTION_AHEAD before an intersection of
    its route to its exit), else behind a lead vehicle (a moving vehicle's centre within
    LEAD_RANGE ahead in the ego's lane, as the lead stratum of selfd/evaluate/strata.py), else
    on a straight, free road."""
    d = world.drivers[0]
    if any(m.s_entry - JUNCTION_AHEAD <= d.s <= m.s_exit for m in d.path.maneuvers):
        return "junction"
    others, (x, y, yaw) = world.others, world.state[0, :3]
    dx, dy = others[:, 0] - x, others[:, 1] - y
    ahead, side = np.cos(yaw) * dx + np.sin(yaw) * dy, -np.sin(yaw) * dx + np.cos(yaw) * dy
    return "lead" if np.any((ahead > 0) & (ahead <= LEAD_RANGE) & (np.abs(side) <= LANE_HALF)) else "straight"


# ---- policies ----

class ExpertPolicy:
    """Privileged oracle: the world's expert driver (speed profile, car following, intersections)
    rolled forward on a copy of the world gives how far the ego should get in each DT; the
    waypoints are the planned route's centre line at those distances, in the ego frame.
    Ignores the image."""

    def __init__(self, k: int = K):
        self.k, self.world = k, None

    def start_episode(self, world: TrafficWorld) -> None:
        self.world = world

    def __call__(self, image: np.ndarray, speed: float, command: int) -> np.ndarray:
        w = self.world
        if w is None:
            raise ClosedLoopError("ExpertPolicy: start_episode(world) was not called")
        ghost = copy.deepcopy(w, memo={id(w.town): w.town, id(w.lanes): w.lanes})  # share the static town
        stride, path, s = int(round(DT / w.dt)), w.drivers[0].path, []
        for n in range(1, self.k * stride + 1):
            ghost.step()
            if n % stride == 0:
                s.append(ghost.drivers[0].s)
        future = path.xy[[path.index(v) for v in s]]
        return to_ego_frame(future, tuple(w.ego[:3]))


class PlannerPolicy:
    """A selfd Planner (eval mode, no gradients) as a closed-loop policy, batch-1 or batched."""

    def __init__(self, model, device: str = "auto"):
        from selfd.core.device import resolve_device

        self.model, self.device = model, resolve_device(device)
        model.to(self.device).eval()
        self.size = input_size(model)

    def __call__(self, image: np.ndarray, speed: float, command: int) -> np.ndarray:
        return self.batch(image[None], np.array([speed]), np.array([command]))[0]

    def batch(self, images: np.ndarray, speeds: np.ndarray, commands: np.ndarray) -> np.ndarray:
        import torch

        check_input_size((images.shape[2], images.shape[1]), self.size, "planner_policy")
        dev = self.device
        with torch.inference_mode():
            x = torch.from_numpy(np.ascontiguousarray(images.transpose(0, 3, 1, 2))).to(dev)
            out = self.model(x, torch.as_tensor(speeds, dtype=torch.float32, device=dev),
                             torch.as_tensor(commands, dtype=torch.int64, device=dev))
        return out["waypoints"].float().cpu().numpy()


def planner_policy(model, device: str = "auto") -> PlannerPolicy:
    """Wrap a selfd Planner as a closed-loop policy (with batch())."""
    return PlannerPolicy(model, device)


# ---- the runner ----

def ego_to_world(points: np.ndarray, pose) -> np.ndarray:
    x, y, yaw = pose
    c, s = np.cos(yaw), np.sin(yaw)
    return np.column_stack([x + c * points[:, 0] - s * points[:, 1], y + s * points[:, 0] + c * points[:, 1]])


def _as_array(boxes: Boxes) -> np.ndarray:
    return np.column_stack([boxes.xy, boxes.yaw, boxes.size[:, :2]]).astype(np.float64)


def contact_kind(world: TrafficWorld, layout: np.ndarray) -> str | None:
    """What the ego box overlaps: "vehicle" (moving), "parked", "layout" (buildings, trees,
    poles: (N, 5) boxes) or None."""
    ego = world.ego_box()
    ego_diagonal = np.hypot(ego[3], ego[4])
    for kind, boxes in (("vehicle", world.others), ("parked", world.parked), ("layout", layout)):
        if len(boxes):
            dx, dy = boxes[:, 0] - ego[0], boxes[:, 1] - ego[1]
            # circumcircles apart cannot overlap: skips the separating-axis test for almost every box
            reach = 0.5 * (np.hypot(boxes[:, 3], boxes[:, 4]) + ego_diagonal)
            boxes = boxes[(np.maximum(np.abs(dx), np.abs(dy)) < 15.0) & (np.hypot(dx, dy) <= reach)]
        if len(boxes) and boxes_overlap(ego, boxes).any():
            return kind
    return None


def traffic_boxes(world: TrafficWorld) -> Boxes:
    o = world.others
    size = np.column_stack([o[:, 3:5], world.height[1:]]).astype(np.float32)
    return Boxes(o[:, :2].astype(np.float32), o[:, 2].astype(np.float32), size,
                 np.full(len(o), VEHICLE, np.int8), world.color[1:].astype(np.uint8))


def painted_scene(town: Town, appearance: Appearance) -> tuple[Boxes, np.ndarray]:
    """The town's boxes in the appearance's palette (the same colours every episode) and
    its layout (buildings, trees, poles) as (N, 5) collision boxes."""
    static = paint_boxes(town.boxes, appearance.palette, np.random.default_rng(town.config.seed))
    return static, _as_array(static)[static.kind != VEHICLE]


def _ask(policy: Policy, images: list[np.ndarray], speeds: list[float], commands: list[int]) -> np.ndarray:
    """One policy call for a batch of observations (a policy without batch() is called per item)."""
    if hasattr(policy, "batch"):
        waypoints = np.asarray(policy.batch(np.stack(images), np.array(speeds), np.array(commands)), np.float64)
    else:
        waypoints = np.stack([np.asarray(policy(*obs), np.float64) for obs in zip(images, speeds, commands)])
    if waypoints.ndim != 3 or waypoints.shape[0] != len(images) or waypoints.shape[2] != 2:
        raise ClosedLoopError(f"run_episode: the policy returned shape {waypoints.shape[1:]}, expected waypoints (K, 2)")
    return waypoints


@dataclass(frozen=True)
class Episode:
    """One episode to drive: `route` (directed edges of the town's lane graph, ending at the
    goal) among n_traffic expert vehicles, seen through `camera` in `appearance`; `observer`
    sees every policy call (e.g. suites.EpisodeVideo). `renderer` (default: a new one seeded
    by `seed`) may be shared by episodes of one town and camera: it caches geometry only."""
    town: Town
    route: Sequence[int]
    appearance: Appearance
    camera: Camera
    n_traffic: int = 0
    seed: int = 0
    observer: Observer | None = None
    renderer: Renderer | None = None


class _Drive:
    """An episode in progress: its world, monitor, controller and trace."""

    def __init__(self, ep: Episode, cfg: ClosedLoopConfig, policy: Policy):
        self.ep, self.cfg = ep, cfg
        self.renderer = ep.renderer or Renderer(ep.camera, ep.town.ground, seed=ep.seed)
        if self.renderer.camera != ep.camera:
            raise ClosedLoopError(f"run_episode: the renderer's camera {self.renderer.camera} is not {ep.camera}")
        self.world = world = TrafficWorld(ep.town, cfg.traffic, np.random.default_rng([ep.seed, 0]), cfg.dt)
        world.reset(ep.n_traffic, route=list(ep.route))
        world.state[0, 3] = 0.0  # NoCrash starts the ego at rest
        self.monitor = RouteMonitor(world.route_ahead(world.progress[1] + 1.0), cfg)
        self.controller = Controller(replace(cfg.controller, control_dt=cfg.dt))
        self.static, self.layout = painted_scene(ep.town, ep.appearance)
        self.noise = np.random.default_rng([ep.seed, 1])
        if hasattr(policy, "start_episode"):
            policy.start_episode(world)
        self.ego, self.contact, self.plan, self.pose = [world.ego], [False], None, None
        self.policy_s = self.sim_s = 0.0
        self.seconds, self.stopped, self.where = Counter(), Counter(), ""

    @property
    def due(self) -> bool:
        return (len(self.ego) - 1) % self.cfg.policy_every == 0

    def observe(self) -> tuple[np.ndarray, float, int]:
        t0, w = time.perf_counter(), self.world
        self.pose = w.ego[:3]
        image = self.renderer.render(tuple(self.pose), Boxes.concat([self.static, traffic_boxes(w)]),
                                     self.ep.town.lights, self.ep.appearance, self.noise)
        self.sim_s += time.perf_counter() - t0
        return image, float(w.ego[3]), int(w.command)

    def take(self, image: np.ndarray, waypoints: np.ndarray, speed: float, command: int) -> None:
        if self.ep.observer is not None:
            self.ep.observer(image, waypoints, speed, command)
        self.plan = ego_to_world(waypoints, self.pose)  # kept in the world frame until the next call

    def advance(self) -> bool:
        """One simulator step; True once the episode has ended."""
        t0, w = time.perf_counter(), self.world
        pose, speed, command = w.ego[:3], float(w.ego[3]), int(w.command)
        w.step(self.controller.step(to_ego_frame(self.plan, tuple(pose)), speed, command))
        touch = contact_kind(w, self.layout)
        self.monitor.update(w.time, w.ego[:2], float(w.ego[3]), touch)
        self.ego.append(w.ego)
        self.contact.append(touch is not None)
        self.where = situation(w)
        self.seconds[self.where] += w.dt
        self.stopped[self.where] += w.dt if w.ego[3] < MOVING else 0.0
        self.sim_s += time.perf_counter() - t0
        return self.monitor.outcome is not None

    def result(self) -> EpisodeResult:
        return EpisodeResult(**self.monitor.scores(), situation=self.where, seconds=dict(self.seconds),
                             stopped=dict(self.stopped), steps=len(self.ego) - 1, policy_seconds=self.policy_s,
                             sim_seconds=self.sim_s, ego=np.array(self.ego), contact=np.array(self.contact),
                             route=self.monitor.route)


def run_episodes(policy: Policy, episodes: Sequence[Episode], cfg: ClosedLoopConfig | None = None,
                 batch: int | None = None, done: Callable[[int, EpisodeResult], None] | None = None
                 ) -> list[EpisodeResult]:
    """Drive every episode, up to `batch` at a time (default: all) in lockstep: each step, one
    policy call for every episode that is due one. A finished episode's place goes to the next
    waiting one. A policy with start_episode(world) (the expert) holds one world: batch 1.
    `done(i, result)` is called as each ends. Results in the order of `episodes`; each is
    deterministic given its seed."""
    cfg = cfg or ClosedLoopConfig()
    batch = 1 if hasattr(policy, "start_episode") else len(episodes) if batch is None else batch
    if batch < 1:
        raise ClosedLoopError(f"run_episodes: batch must be >= 1, got {batch}")
    todo, active, results = list(range(len(episodes)))[::-1], {}, [None] * len(episodes)
    while todo or active:
        while todo and len(active) < batch:
            i = todo.pop()
            active[i] = _Drive(episodes[i], cfg, policy)
        due = [d for d in active.values() if d.due]
        if due:
            obs = [d.observe() for d in due]
            t0 = time.perf_counter()
            waypoints = _ask(policy, *map(list, zip(*obs)))
            share = (time.perf_counter() - t0) / len(due)
            for d, (image, speed, command), wp in zip(due, obs, waypoints):
                d.policy_s += share
                d.take(image, wp, speed, command)
        for i in [i for i, d in active.items() if d.advance()]:
            results[i] = active.pop(i).result()
            if done is not None:
                done(i, results[i])
    return results


def run_episode(policy: Policy, town: Town, route: Sequence[int], appearance: Appearance, camera: Camera,
                cfg: ClosedLoopConfig | None = None, *, n_traffic: int = 0, seed: int = 0,
                renderer: Renderer | None = None, observer: Observer | None = None) -> EpisodeResult:
    """Drive `policy` along `route` (one Episode, see run_episodes). A policy may define
    start_episode(world), called once after the world is reset. Deterministic given the seed."""
    return run_episodes(policy, [Episode(town, route, appearance, camera, n_traffic, seed, observer, renderer)],
                        cfg)[0]
