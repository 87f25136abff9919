"""Optional CARLA backend: the closed-loop runner against a CARLA 0.9.x server through the
`carla` client package (`pip install carla==<the server's version>`).

UNTESTED AGAINST A LIVE SERVER: no CARLA server was available while writing it. What runs
without one is tested (route XML parsing, control mapping, commands along a route, the
missing-package and no-server errors); the scoring is the embedded world's RouteMonitor.
The throttle/brake mapping (`CarlaConfig.throttle_accel`, `brake_decel`) is a first guess.

Frames: CARLA's world is left-handed (y to the right, yaw clockwise, degrees); everything
past this module's boundary is selfd's right-handed frame (y_selfd = -y, yaw_selfd = -yaw),
so policy, controller and scoring are shared with the embedded world.
"""
from __future__ import annotations

import math
import queue
import xml.etree.ElementTree as ET
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from selfd.core.camera import Camera
from selfd.data.schema import FORWARD, to_ego_frame
from selfd.errors import SelfdError
from selfd.evaluate.closed_loop import ClosedLoopConfig, EpisodeResult, Policy, RouteMonitor, ego_to_world
from selfd.evaluate.controller import Controller
from selfd.world.routes import arc_length, command_for_turn, resample

# The suites' weathers as CARLA presets (NoCrash's train weathers and a test one).
CARLA_WEATHERS = {"day_clear": "ClearNoon", "day_cloudy": "CloudyNoon", "dusk_clear": "ClearSunset",
                  "dusk_rain": "SoftRainSunset"}


class CarlaError(SelfdError):
    """Missing client package, no server, or a bad route file."""


@dataclass(frozen=True)
class CarlaRoute:
    id: str
    town: str
    points: np.ndarray  # (N, 3) x, y, z in selfd's frame
    yaw: float  # radians, selfd's frame, at the first point


@dataclass(frozen=True)
class CarlaConfig:
    host: str = "localhost"
    port: int = 2000
    timeout_s: float = 10.0
    vehicle: str = "vehicle.lincoln.mkz_2017"
    max_steer_deg: float = 70.0  # front-wheel angle at steer = 1
    throttle_accel: float = 3.5  # m/s^2 at full throttle (guess)
    brake_decel: float = 8.0  # m/s^2 at full brake (guess)
    wheelbase: float = 2.9  # metres, the mkz's


def parse_routes(path: str | Path) -> list[CarlaRoute]:
    """Routes of a CARLA leaderboard route file: 1.0 (<route><waypoint x y z yaw/>) or
    2.0 (<route><waypoints><position x y z/>)."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as e:
        raise CarlaError(f"{path}: not a readable route XML ({e})") from None
    routes = []
    for r in root.iter("route"):
        pts = r.findall("waypoint") or r.findall("waypoints/position")
        try:
            xyz = np.array([[float(p.get(k)) for k in "xyz"] for p in pts], np.float64).reshape(-1, 3)
            yaw = float(pts[0].get("yaw", "nan")) if pts else math.nan
        except (TypeError, ValueError):
            raise CarlaError(f"{path}: route {r.get('id')!r} has a waypoint without numeric x, y, z") from None
        if len(xyz) < 2 or not r.get("town"):
            raise CarlaError(f"{path}: route {r.get('id')!r} needs a town and at least 2 waypoints")
        xyz[:, 1] *= -1  # CARLA's left-handed y -> selfd's
        d = xyz[1, :2] - xyz[0, :2]
        heading = -math.radians(yaw) if math.isfinite(yaw) else math.atan2(d[1], d[0])
        routes.append(CarlaRoute(str(r.get("id")), str(r.get("town")), xyz, heading))
    if not routes:
        raise CarlaError(f"{path}: no <route> elements")
    return routes


def vehicle_control(steer: float, accel: float, cfg: CarlaConfig) -> tuple[float, float, float]:
    """Controller output (steer rad, + left; accel m/s^2) -> CARLA (throttle, steer, brake);
    CARLA's steer is + right, in [-1, 1] of the maximum wheel angle."""
    s = float(np.clip(-steer / math.radians(cfg.max_steer_deg), -1.0, 1.0))
    throttle = float(np.clip(accel / cfg.throttle_accel, 0.0, 1.0))
    brake = float(np.clip(-accel / cfg.brake_decel, 0.0, 1.0))
    return throttle, s, brake


def route_command(route: np.ndarray, index: int, speed: float, step: float = 0.5) -> int:
    """LEFT/FORWARD/RIGHT from the route's heading change over the next max(12 m, 3 s) + 10 m
    (the embedded world announces a turn about that far ahead)."""
    ahead = int((max(12.0, 3.0 * speed) + 10.0) / step)
    i, j = min(index, len(route) - 2), min(index + ahead, len(route) - 1)
    if j <= i:
        return FORWARD
    a, b = route[i + 1] - route[i], route[j] - route[max(j - 1, i)]
    return command_for_turn(math.atan2(b[1], b[0]) - math.atan2(a[1], a[0]))


def import_carla():
    try:
        import carla
    except ImportError:
        raise CarlaError("CARLA backend: the `carla` client package is not installed; "
                         "pip install carla==<your CARLA server's version>") from None
    return carla


class CarlaBackend:
    """A connected CARLA client; run_episode mirrors closed_loop.run_episode."""

    def __init__(self, cfg: CarlaConfig | None = None):
        self.cfg = cfg or CarlaConfig()
        self.carla = import_carla()
        self.client = self.carla.Client(self.cfg.host, self.cfg.port)
        self.client.set_timeout(self.cfg.timeout_s)
        try:
            self.server_version = self.client.get_server_version()
        except RuntimeError as e:
            raise CarlaError(f"CARLA backend: no server answers at {self.cfg.host}:{self.cfg.port} "
                             f"within {self.cfg.timeout_s:g} s ({e})") from None

    def run_episode(self, policy: Policy, route: CarlaRoute, weather: str, camera: Camera,
                    cfg: ClosedLoopConfig | None = None, n_traffic: int = 0, seed: int = 0) -> EpisodeResult:
        cfg, carla = cfg or ClosedLoopConfig(), self.carla
        world = self.client.get_world()
        if not world.get_map().name.endswith(route.town):
            world = self.client.load_world(route.town)
        preset = CARLA_WEATHERS.get(weather, weather)
        if not hasattr(carla.WeatherParameters, preset):
            raise CarlaError(f"CARLA backend: unknown weather {weather!r}")
        original = world.get_settings()  # a copy: restored at the end
        world.apply_settings(synchronous(world.get_settings(), cfg.dt))
        world.set_weather(getattr(carla.WeatherParameters, preset))
        actors = []
        try:
            ego, images, hits = self._spawn(world, route, camera, n_traffic, seed, actors)
            return self._drive(world, ego, images, hits, policy, route, camera, cfg)
        finally:
            for a in reversed(actors):
                a.destroy()
            self.client.get_trafficmanager().set_synchronous_mode(False)
            world.apply_settings(original)

    def _spawn(self, world, route: CarlaRoute, camera: Camera, n_traffic: int, seed: int, actors: list):
        carla, lib = self.carla, world.get_blueprint_library()
        x, y, z = route.points[0]
        start = carla.Transform(carla.Location(x=x, y=-y, z=z + 0.5), carla.Rotation(yaw=-math.degrees(route.yaw)))
        ego = world.spawn_actor(lib.find(self.cfg.vehicle), start)
        actors.append(ego)
        bp = lib.find("sensor.camera.rgb")
        for key, value in (("image_size_x", camera.width), ("image_size_y", camera.height), ("fov", camera.fov_deg)):
            bp.set_attribute(key, str(value))
        mount = carla.Transform(carla.Location(x=camera.forward_offset, y=-camera.lateral_offset,
                                               z=camera.mount_height), carla.Rotation(pitch=-camera.pitch_deg))
        cam = world.spawn_actor(bp, mount, attach_to=ego)
        col = world.spawn_actor(lib.find("sensor.other.collision"), carla.Transform(), attach_to=ego)
        actors += [cam, col]
        images, hits = queue.Queue(), {}
        cam.listen(images.put)
        col.listen(lambda e: hits.setdefault(e.frame, "vehicle" if e.other_actor.type_id.startswith("vehicle")
                                             else "layout"))
        rng, tm = np.random.default_rng(seed), self.client.get_trafficmanager()
        tm.set_synchronous_mode(True)
        spawns, cars = world.get_map().get_spawn_points(), lib.filter("vehicle.*")
        for k in rng.permutation(len(spawns))[:n_traffic]:
            car = world.try_spawn_actor(cars[int(rng.integers(len(cars)))], spawns[k])
            if car is not None:
                car.set_autopilot(True, tm.get_port())
                actors.append(car)
        return ego, images, hits

    def _drive(self, world, ego, images, hits, policy, route: CarlaRoute, camera: Camera,
               cfg: ClosedLoopConfig) -> EpisodeResult:
        xy = route.points[:, :2]
        dense = resample(xy, np.arange(0.0, arc_length(xy)[-1], 1.0))[0]
        monitor = RouteMonitor(np.vstack([dense, xy[-1:]]), cfg)
        controller = Controller(replace(cfg.controller, control_dt=cfg.dt, wheelbase=self.cfg.wheelbase))
        trace, plan, step = [], None, 0
        while monitor.outcome is None:
            frame = world.tick()
            image = _rgb(images, frame, self.cfg.timeout_s)
            tf, v = ego.get_transform(), ego.get_velocity()
            pose = (tf.location.x, -tf.location.y, -math.radians(tf.rotation.yaw))
            speed = math.hypot(v.x, v.y)
            command = route_command(monitor.route, monitor.i, speed)
            if step % cfg.policy_every == 0:
                plan = ego_to_world(np.asarray(policy(image, speed, command), np.float64), pose)
            steer, accel = controller.step(to_ego_frame(plan, pose), speed, command)
            ego.apply_control(self.carla.VehicleControl(*vehicle_control(steer, accel, self.cfg)))
            monitor.update((step + 1) * cfg.dt, pose[:2], speed, hits.get(frame))
            trace.append((*pose, speed, frame in hits))
            step += 1
        t = np.array(trace)
        return EpisodeResult(**monitor.scores(), steps=step, ego=t[:, :4], contact=t[:, 4].astype(bool),
                             route=monitor.route)


def synchronous(settings, dt: float):
    """Synchronous mode at a fixed step (get_settings returns a fresh copy each call)."""
    settings.synchronous_mode, settings.fixed_delta_seconds = True, dt
    return settings


def _rgb(images: queue.Queue, frame: int, timeout: float) -> np.ndarray:
    """The camera image of `frame` as RGB uint8 (CARLA delivers BGRA)."""
    while True:
        try:
            img = images.get(timeout=timeout)
        except queue.Empty:
            raise CarlaError(f"CARLA backend: no camera image for frame {frame} within {timeout:g} s") from None
        if img.frame >= frame:
            raw = np.frombuffer(img.raw_data, np.uint8).reshape(img.height, img.width, 4)
            return np.ascontiguousarray(raw[..., 2::-1])
