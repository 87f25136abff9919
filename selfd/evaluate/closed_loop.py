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
"""
from __future__ import annotations

import copy
import time
from collections import Counter
from dataclasses import dataclass, field, fields, replace
from typing import Callable, Sequence

import numpy as np

from selfd.data.schema import DT, K, to_ego_frame
from selfd.errors import SelfdError
from selfd.evaluate.controller import Controller, ControllerConfig
from selfd.world.appearance import Appearance, paint_boxes
from selfd.world.camera import Camera
from selfd.world.render import Renderer
from selfd.world.routes import arc_length, resample
from selfd.world.scene import VEHICLE, Boxes
from selfd.world.town import Town
from selfd.world.traffic import DriverProfile, TrafficWorld, boxes_overlap

Policy = Callable[[np.ndarray, float, int], np.ndarray]  # (image HxWx3 uint8, speed, command) -> (K, 2)
Observer = Callable[[np.ndarray, np.ndarray, float, int], None]  # (image, waypoints, speed, command)
OUTCOMES = ("success", "collision", "timeout", "off_route", "stuck")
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
    steps: int = 0
    policy_seconds: float = 0.0  # wall time inside the policy
    sim_seconds: float = 0.0  # wall time of everything else (render, control, world, scoring)
    ego: np.ndarray | None = None  # (T, 4) x, y, yaw, speed trace, world frame
    contact: np.ndarray | None = None  # (T,) bool
    route: np.ndarray | None = None  # (M, 2) the route's centre line
    video: str | None = None
    topdown: str | None = None

    def row(self) -> dict:
        """The scalar fields, for tables and tracking."""
        out = {f.name: getattr(self, f.name) for f in fields(self)
               if f.name not in ("ego", "contact", "route", "collision_kinds")}
        return out | {f"collisions_{k}": v for k, v in self.collision_kinds.items()}


def summarize(results: Sequence[EpisodeResult]) -> dict:
    """Suite metrics: sr (% successful episodes), rc (mean route completion %), coll_per_10km."""
    if not results:
        raise ClosedLoopError("summarize: no episodes")
    metres = float(sum(r.distance for r in results))
    events = int(sum(r.collisions for r in results))
    return dict(sr=100.0 * float(np.mean([r.success for r in results])),
                rc=float(np.mean([r.route_completion for r in results])),
                coll_per_10km=collisions_per_10km(events, metres), collisions=events, km=metres / 1000,
                episodes=len(results), **{o: sum(r.outcome == o for r in results) for o in OUTCOMES})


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


def planner_policy(model, device: str = "auto") -> Policy:
    """Wrap a selfd Planner (eval mode, no gradients) as a closed-loop policy."""
    import torch

    from selfd.train.ddp import resolve_device

    dev = resolve_device(device)
    model.to(dev).eval()
    w, h = model.cfg.image_size

    def policy(image: np.ndarray, speed: float, command: int) -> np.ndarray:
        if image.shape != (h, w, 3):
            raise ClosedLoopError(f"planner_policy: the model takes {w}x{h} images, the camera gives "
                                  f"{image.shape[1]}x{image.shape[0]}; render at the model's image_size")
        with torch.inference_mode():
            x = torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1)))[None].to(dev)
            out = model(x, torch.tensor([speed], dtype=torch.float32, device=dev),
                        torch.tensor([command], dtype=torch.int64, device=dev))
        return out["waypoints"][0].float().cpu().numpy()

    return policy


# ---- the runner ----

def ego_to_world(points: np.ndarray, pose) -> np.ndarray:
    x, y, yaw = pose
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([x + c * points[:, 0] - s * points[:, 1], y + s * points[:, 0] + c * points[:, 1]], -1)


def _as_array(boxes: Boxes) -> np.ndarray:
    return np.column_stack([boxes.xy, boxes.yaw, boxes.size[:, :2]]).astype(np.float64)


def contact_kind(world: TrafficWorld, layout: np.ndarray) -> str | None:
    """What the ego box overlaps: "vehicle" (moving), "parked", "layout" (buildings, trees,
    poles: (N, 5) boxes) or None."""
    ego = world.ego_box()
    for kind, boxes in (("vehicle", world.others), ("parked", world.parked), ("layout", layout)):
        if len(boxes):
            d = boxes[:, :2] - ego[:2]
            # circumcircles apart cannot overlap: skips the separating-axis test for almost every box
            reach = 0.5 * (np.hypot(boxes[:, 3], boxes[:, 4]) + np.hypot(ego[3], ego[4]))
            boxes = boxes[(np.abs(d).max(1) < 15.0) & (np.hypot(d[:, 0], d[:, 1]) <= reach)]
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


def _ask(policy: Policy, image: np.ndarray, speed: float, command: int) -> np.ndarray:
    waypoints = np.asarray(policy(image, speed, command), np.float64)
    if waypoints.ndim != 2 or waypoints.shape[1] != 2:
        raise ClosedLoopError(f"run_episode: the policy returned shape {waypoints.shape}, expected waypoints (K, 2)")
    return waypoints


def run_episode(policy: Policy, town: Town, route: Sequence[int], appearance: Appearance, camera: Camera,
                cfg: ClosedLoopConfig | None = None, *, n_traffic: int = 0, seed: int = 0,
                renderer: Renderer | None = None, observer: Observer | None = None) -> EpisodeResult:
    """Drive `policy` along `route` (directed edges of the town's lane graph, ending at the
    goal) among n_traffic expert vehicles, seen through `camera` in `appearance`. A policy
    may define start_episode(world), called once after the world is reset; `observer` sees
    every policy call (e.g. suites.EpisodeVideo). Deterministic given the seed."""
    cfg = cfg or ClosedLoopConfig()
    world = TrafficWorld(town, cfg.traffic, np.random.default_rng([seed, 0]), cfg.dt)
    world.reset(n_traffic, route=list(route))
    world.state[0, 3] = 0.0  # NoCrash starts the ego at rest
    monitor = RouteMonitor(world.route_ahead(world.progress[1] + 1.0), cfg)
    controller = Controller(replace(cfg.controller, control_dt=cfg.dt))
    renderer = renderer or Renderer(camera, town.ground, seed=seed)
    if renderer.camera != camera:
        raise ClosedLoopError(f"run_episode: the renderer's camera {renderer.camera} is not {camera}")
    static, layout = painted_scene(town, appearance)
    noise = np.random.default_rng([seed, 1])
    if hasattr(policy, "start_episode"):
        policy.start_episode(world)
    ego, contact, plan, start, spent = [world.ego], [False], None, time.perf_counter(), [0.0, 0.0]
    while monitor.outcome is None:
        pose, speed, command = world.ego[:3], float(world.ego[3]), int(world.command)
        if (len(ego) - 1) % cfg.policy_every == 0:
            image = renderer.render(tuple(pose), Boxes.concat([static, traffic_boxes(world)]), town.lights,
                                    appearance, noise)
            t0 = time.perf_counter()
            waypoints = _ask(policy, image, speed, command)
            t1 = time.perf_counter()
            if observer is not None:
                observer(image, waypoints, speed, command)
            spent[0], spent[1] = spent[0] + t1 - t0, spent[1] + time.perf_counter() - t1
            plan = ego_to_world(waypoints, pose)  # kept in the world frame until the next call
        world.step(controller.step(to_ego_frame(plan, tuple(pose)), speed, command))
        touch = contact_kind(world, layout)
        monitor.update(world.time, world.ego[:2], float(world.ego[3]), touch)
        ego.append(world.ego)
        contact.append(touch is not None)
    return EpisodeResult(**monitor.scores(), steps=len(ego) - 1, policy_seconds=spent[0],
                         sim_seconds=time.perf_counter() - start - sum(spent), ego=np.array(ego),
                         contact=np.array(contact), route=monitor.route)
