"""Route suites for closed-loop evaluation, mirroring CARLA's NoCrash benchmark (regular traffic).

`nocrash_regular`: Town 1 (training town: labelled and unlabelled training data come from
it) and Town 2 (testing town, never in labelled data), each a fixed embedded-world town with
25 fixed routes (deterministic from the town; a few hundred metres, each with at least one
turn) and regular traffic. Four weathers, as NoCrash's train/test weathers:

    day/clear    (CARLA ClearNoon)       train
    day/cloudy   (CARLA CloudyNoon)      train
    dusk/clear   (CARLA ClearSunset)     train
    dusk/rain    (CARLA SoftRainSunset)  test only: never in labelled training data

(SelfD, Sec. 4: "25 predefined routes in Town 2 under four different weathers, one of which
is not seen in annotated data"; unlabelled data may contain it.) Town 1: a 4 x 3 block grid,
15 moving vehicles, "boston" palette; Town 2: an irregular 3 x 3 block town (T junctions,
curves), 12 vehicles, "pittsburgh" palette: a new layout and look, as CARLA's Town02 is to
Town01. Pedestrians are not modelled. The camera is LBC's (90 deg FOV, 1.4 m, level); the
training data (suite_samples) must be rendered by the same one.
"""
from __future__ import annotations

import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from itertools import count
from pathlib import Path
from typing import Iterator

import numpy as np
from tqdm import tqdm

from selfd.core.camera import Camera
from selfd.data.schema import COMMANDS, DT, FORWARD, K, Sample
from selfd.errors import SelfdError
from selfd.evaluate.closed_loop import (FAILURES, SITUATION_TEXT, ClosedLoopConfig, Episode, EpisodeResult,
                                        Policy, painted_scene, run_episodes, summarize)
from selfd.world.appearance import Appearance, get_palette
from selfd.world.generate import SIM_DT, WARMUP_S, future_agents, moving_boxes, stable_seed, waypoints
from selfd.world.recovery import RecoveryNoise, simulate_recovery
from selfd.world.render import Renderer
from selfd.world.routes import LaneGraph, Path as RoutePath
from selfd.world.scene import Boxes
from selfd.world.town import Town, TownConfig, make_town
from selfd.world.traffic import DriverProfile, simulate


class SuiteError(SelfdError):
    """Unknown suite, town or weather."""


@dataclass(frozen=True)
class SuiteWeather:
    name: str
    time_of_day: str
    weather: str
    train: bool  # may appear in labelled training data

    def appearance(self, palette: str) -> Appearance:
        rain = self.weather == "rain"
        return Appearance(get_palette(palette), self.time_of_day, self.weather, noise_std=2.0,
                          rain_intensity=0.6 if rain else 0.0, blur=0.5 if rain else 0.0)


@dataclass(frozen=True)
class SuiteTown:
    name: str
    config: TownConfig
    palette: str
    n_traffic: int  # "regular" traffic: moving expert vehicles
    train: bool  # the training town


@dataclass(frozen=True)
class Suite:
    name: str
    towns: tuple[SuiteTown, ...]
    weathers: tuple[SuiteWeather, ...]
    n_routes: int = 25  # NoCrash's; a table may ask for more, drawn the same way (make_routes)
    route_length: tuple[float, float] = (250.0, 500.0)  # metres
    fov_deg: float = 90.0  # LBC's front camera
    mount_height: float = 1.4
    pitch_deg: float = 0.0

    def town(self, name: str) -> SuiteTown:
        for t in self.towns:
            if t.name == name:
                return t
        raise SuiteError(f"suite {self.name}: unknown town {name!r}; known: {[t.name for t in self.towns]}")

    def weather(self, name: str) -> SuiteWeather:
        for w in self.weathers:
            if w.name == name:
                return w
        raise SuiteError(f"suite {self.name}: unknown weather {name!r}; known: {[w.name for w in self.weathers]}")

    @property
    def train_weathers(self) -> tuple[SuiteWeather, ...]:
        return tuple(w for w in self.weathers if w.train)

    def camera(self, width: int, height: int) -> Camera:
        """The suite's front camera at an image size (training data must use the same one)."""
        return Camera(width, height, fov_deg=self.fov_deg, mount_height=self.mount_height,
                      pitch_deg=self.pitch_deg)


NOCRASH_REGULAR = Suite(
    "nocrash_regular",
    towns=(SuiteTown("town1", TownConfig(seed=1001, style="grid", blocks=(4, 3)), "boston", 15, True),
           SuiteTown("town2", TownConfig(seed=2002, style="irregular", blocks=(3, 3)), "pittsburgh", 12, False)),
    weathers=(SuiteWeather("day_clear", "day", "clear", True), SuiteWeather("day_cloudy", "day", "cloudy", True),
              SuiteWeather("dusk_clear", "dusk", "clear", True), SuiteWeather("dusk_rain", "dusk", "rain", False)))
SUITES = {s.name: s for s in (NOCRASH_REGULAR,)}


def get_suite(name: str) -> Suite:
    if name not in SUITES:
        raise SuiteError(f"unknown suite {name!r}; known: {', '.join(SUITES)}")
    return SUITES[name]


@lru_cache(maxsize=8)
def load_town(config: TownConfig) -> tuple[Town, LaneGraph]:
    """A suite town and its lane graph, built once per process (towns are not mutated)."""
    town = make_town(config)
    return town, LaneGraph(town)


def route_length(lanes: LaneGraph, route: list[int]) -> tuple[float, list[int]]:
    """Length (m) of a route of directed edges and the commands of its intersections."""
    path = RoutePath(lanes, route[0])
    for de in route[1:]:
        path.extend(de)
    return path.end_s, [m.command for m in path.maneuvers]


def make_routes(suite: Suite, town: str, tries: int = 2000) -> list[list[int]]:
    """The town's n_routes fixed routes: random walks (no U-turns, no edge twice) whose length
    falls in suite.route_length and that turn at least once; deterministic from the town, and the
    first n of a longer list are the n (more routes extend the suite; issue 30)."""
    return [list(r) for r in _routes(suite, town, tries)]


@lru_cache(maxsize=16)
def _routes(suite: Suite, town: str, tries: int) -> tuple[tuple[int, ...], ...]:
    st = suite.town(town)
    _, lanes = load_town(st.config)
    lo, hi = suite.route_length
    rng = np.random.default_rng(stable_seed("routes", st.config.seed, lo, hi))
    routes: list[tuple[int, ...]] = []
    for _ in range(tries):
        if len(routes) == suite.n_routes:
            return tuple(routes)
        route = [int(rng.integers(len(lanes)))]
        while (length := route_length(lanes, route))[0] < lo:
            options = [int(o) for o in lanes.options(route[-1]) if int(o) not in route]
            if not options:
                break
            route.append(int(rng.choice(options)))
        if lo <= length[0] <= hi and any(c != FORWARD for c in length[1]) and tuple(route) not in routes:
            routes.append(tuple(route))
    raise SuiteError(f"suite {suite.name}: town {town} yields only {len(routes)} of {suite.n_routes} "
                     f"routes {lo:g}-{hi:g} m long with a turn; widen route_length")


def run_suite(policy: Policy, suite: Suite, town: str = "town2", image_size: tuple[int, int] = (384, 160),
              weathers: tuple[str, ...] | None = None, cfg: ClosedLoopConfig | None = None,
              artefacts_dir: str | Path | None = None, record: int = 1, seed: int = 0,
              batch: int | None = None) -> dict:
    """Every (route, weather) episode of a suite town, `batch` at a time in lockstep (default:
    all; closed_loop.run_episodes): {"sr", "rc", "coll_per_10km", "km", "episodes", outcome
    counts, "by_weather": {weather: the same}, "rows": one dict per episode, "records"}. With
    artefacts_dir, the first `record` successful and the first `record` failed episodes (route,
    then weather order) get an mp4 and a top-down PNG there; their rows carry the file paths
    ("video", "topdown") and "records" lists them ({"kind": success | failure, "route",
    "weather", "outcome", "video", "topdown"}). "failures": the first failed episode of each kind
    (FAILURES; {"failure", "route", "weather", "situation", "route_completion", "index"}), drawn
    from above side by side in artefacts_dir/FAILURE_STRIP where episodes are recorded."""
    cfg = cfg or ClosedLoopConfig()
    st = suite.town(town)
    chosen = [suite.weather(w) for w in weathers] if weathers else list(suite.weathers)
    tw, _ = load_town(st.config)
    camera = suite.camera(*image_size)
    renderer = Renderer(camera, tw.ground, seed=seed)
    jobs = [(r, route, w) for r, route in enumerate(make_routes(suite, town)) for w in chosen]
    with _scratch(artefacts_dir if record > 0 else None) as tmp:
        logs = [FrameLog(tmp / f"{i}.avi", camera, cfg.policy_hz) if tmp else None for i in range(len(jobs))]
        episodes = [Episode(tw, route, w.appearance(st.palette), camera, st.n_traffic,
                            stable_seed(seed, town, r, w.name) % 2**32, log, renderer)
                    for (r, route, w), log in zip(jobs, logs)]
        bar = tqdm(total=len(jobs), desc=f"closed loop {suite.name}/{town}", unit="episode", disable=None)
        results = run_episodes(policy, episodes, cfg, batch, done=lambda i, res: bar.update())
        bar.close()
        for log in logs if tmp else []:
            log.writer.release()
        records = {i: _keep(logs[i], results[i], town, jobs[i][0], jobs[i][2], tw, Path(artefacts_dir))
                   for i in (pick_records(results, record) if tmp else [])}
    failures = [dict(failure=f, route=jobs[i][0], weather=jobs[i][2].name, situation=results[i].situation,
                     route_completion=results[i].route_completion, index=i)
                for f, i in first_failures(results).items()]
    if artefacts_dir is not None and record > 0 and failures:
        strip = [(f"{f['failure']}\nroute {f['route']:02d}, {f['weather']}, {SITUATION_TEXT[f['situation']]}",
                  results[f["index"]]) for f in failures]
        plot_failures(strip, tw, Path(artefacts_dir) / FAILURE_STRIP)
    rows = [dict(town=town, route=r, weather=w.name, unseen_weather=not w.train, **res.row())
            | {k: records[i][k] for k in ("video", "topdown") if i in records}
            for i, ((r, _, w), res) in enumerate(zip(jobs, results))]
    out = summarize(results)
    out["by_weather"] = {w.name: summarize([res for (_, _, ww), res in zip(jobs, results) if ww == w])
                         for w in chosen}
    return out | {"rows": rows, "records": list(records.values()), "failures": failures}


FAILURE_STRIP = "failures.png"  # in artefacts_dir: the first failed episode of each kind from above
FAILURE_INDEX = "failures.json"  # beside it, the closed_loop stage's list of those episodes


@contextmanager
def _scratch(artefacts_dir: str | Path | None) -> Iterator[Path | None]:
    """A temporary directory inside artefacts_dir (None without one)."""
    if artefacts_dir is None:
        yield None
        return
    Path(artefacts_dir).mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=artefacts_dir) as tmp:
        yield Path(tmp)


def _keep(log: "FrameLog", res: EpisodeResult, town_name: str, route: int, weather: SuiteWeather, town: Town,
          out: Path) -> dict:
    """Write one episode's mp4 and top-down PNG into `out`; its record."""
    kind = "success" if res.success else "failure"
    name = f"{kind}_{town_name}_r{route:02d}_{weather.name}"
    return dict(kind=kind, route=route, weather=weather.name, outcome=res.outcome,
                route_completion=res.route_completion, video=log.export(out / f"{name}.mp4"),
                topdown=plot_topdown(res, town, out / f"{name}_topdown.png", f"{town_name} r{route:02d} {weather.name}"))


def pick_records(results: list[EpisodeResult], n: int) -> list[int]:
    """Indices of the first n successful and the first n failed episodes, in episode order."""
    wins = [i for i, r in enumerate(results) if r.success][:n]
    losses = [i for i, r in enumerate(results) if not r.success][:n]
    return sorted(wins + losses)


GOLDEN = 0.6180339887498949


def recovery_scene(scene: int, share: float) -> bool:
    """Whether a scene is recovery data: a golden-ratio sequence puts any run of n scenes at
    n x share recovery scenes to within one, and a larger share keeps a smaller one's."""
    return (scene * GOLDEN) % 1.0 < share


def suite_samples(suite: Suite, town: str, samples: int, image_size: tuple[int, int], labelled: bool = True,
                  split: str = "train", weathers: tuple[str, ...] | None = None, seed: int = 0,
                  scene_seconds: float = 20.0, sample_hz: float = 2.0, recovery: float = 0.0,
                  noise: RecoveryNoise = RecoveryNoise()) -> Iterator[Sample]:
    """Expert driving in a suite town as Samples (Table 5's training and open-loop data), seen
    by the suite's camera: scenes of scene_seconds on random routes in the town's regular
    traffic, key frames at sample_hz, one weather per scene cycling over `weathers` (default:
    the train weathers if labelled, all four if not). Every other scene starts with the expert
    at rest and is sampled from then on: NoCrash episodes start at rest, and a planner that
    never saw the car pull away from a standstill keeps it standing. A `recovery` share of the
    scenes is recovery data (selfd/world/recovery.py): the expert's controls perturbed by
    `noise`, each frame labelled with its clean plan from the perturbed state (unlabelled
    splits: the same frames, no labels). Scenes are seeded by (town, split, seed): give the
    labelled and the unlabelled portion of a town different splits."""
    if not 0.0 <= recovery <= 1.0:
        raise SuiteError(f"suite_samples: recovery is a share of scenes in [0, 1], got {recovery}")
    st = suite.town(town)
    tw, _ = load_town(st.config)
    renderer = Renderer(suite.camera(*image_size), tw.ground, seed=seed)
    default = suite.train_weathers if labelled else suite.weathers
    chosen = [suite.weather(w) for w in weathers] if weathers else default
    stride, first = int(round(1 / (sample_hz * SIM_DT))), int(round(WARMUP_S / SIM_DT))
    emitted = 0
    for scene in count():
        rng = np.random.default_rng(stable_seed(suite.name, town, split, scene, seed))
        profile = DriverProfile(cruise=float(rng.uniform(7.0, 10.0)))
        at_rest = scene % 2 == 1
        steps = [(0 if at_rest else first) + j * stride for j in range(int(scene_seconds * sample_hz))]
        duration = WARMUP_S + scene_seconds + K * DT + SIM_DT
        if recovery_scene(scene, recovery):
            noise_rng = np.random.default_rng(stable_seed(suite.name, town, split, scene, seed, "recovery"))
            ep, plans = simulate_recovery(tw, profile, duration, st.n_traffic, rng, noise_rng, SIM_DT, at_rest,
                                          noise, steps if labelled else ())
        else:
            ep, plans = simulate(tw, profile, duration, st.n_traffic, rng, SIM_DT, start_at_rest=at_rest), None
        w = chosen[scene % len(chosen)]
        app = w.appearance(st.palette)
        static, _ = painted_scene(tw, app)
        meta = dict(dataset=f"{suite.name}_{town}", split=split, scene=f"{suite.name}-{town}-{split}-{scene:05d}",
                    city=st.palette, time_of_day=w.time_of_day, weather=w.weather, labelled=labelled)
        for j, k in enumerate(steps):
            boxes = Boxes.concat([static, moving_boxes(ep, k)])
            image = renderer.render(tuple(ep.ego[k, :3]), boxes, tw.lights, app, rng)
            label = (plans[k] if plans is not None else waypoints(ep, k)) if labelled else None
            yield Sample(image, float(ep.ego[k, 3]), int(ep.command[k]), label,
                         dict(meta, frame=j, timestamp=float(ep.t[k])), future_agents(ep, k, tw.parked))
            emitted += 1
            if emitted == samples:
                return


# ---- artefacts ----

class EpisodeVideo:
    """run_episode observer writing the camera view with the predicted waypoints (projected
    by the camera) as an mp4 (OpenCV mp4v), upscaled to at least min_width pixels."""

    def __init__(self, path: str | Path, camera: Camera, fps: float, min_width: int = 384):
        import cv2

        self.cv2, self.path, self.camera = cv2, Path(path), camera
        self.scale = max(1, -(-min_width // camera.width))
        self.path.parent.mkdir(parents=True, exist_ok=True)
        size = (camera.width * self.scale, camera.height * self.scale)
        self.writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
        if not self.writer.isOpened():
            raise SelfdError(f"{self.path}: OpenCV cannot write mp4v video here")

    def __call__(self, image: np.ndarray, waypoints: np.ndarray, speed: float, command: int) -> None:
        cv2, s = self.cv2, self.scale
        frame = cv2.resize(image, None, fx=s, fy=s, interpolation=cv2.INTER_NEAREST)[..., ::-1].copy()
        uv, depth = self.camera.project(np.column_stack([waypoints, np.zeros(len(waypoints))]))
        for (u, v), d in zip(uv * s, depth):
            if d > 0.5 and abs(u) < 1e4 and abs(v) < 1e4:
                cv2.circle(frame, (int(u), int(v)), max(2, s), (0, 220, 255), -1)
        cv2.putText(frame, f"{speed:4.1f} m/s {COMMANDS[command]}", (4, 12 + 2 * s), cv2.FONT_HERSHEY_SIMPLEX,
                    0.35 + 0.1 * s, (255, 255, 255), 1, cv2.LINE_AA)
        self.writer.write(frame)

    def close(self) -> str:
        self.writer.release()
        return str(self.path)


class FrameLog:
    """run_episode observer that keeps an episode cheaply (the camera frames as a native-size
    MJPG file, the plans in memory) until export() writes it as an EpisodeVideo, so every
    episode of a lockstep batch can be kept until its outcome is known."""

    def __init__(self, path: str | Path, camera: Camera, fps: float):
        import cv2

        self.cv2, self.path, self.camera, self.fps, self.calls = cv2, Path(path), camera, fps, []
        self.writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"MJPG"), fps,
                                      (camera.width, camera.height))
        if not self.writer.isOpened():
            raise SelfdError(f"{self.path}: OpenCV cannot write MJPG video here")

    def __call__(self, image: np.ndarray, waypoints: np.ndarray, speed: float, command: int) -> None:
        self.writer.write(np.ascontiguousarray(image[..., ::-1]))
        self.calls.append((np.asarray(waypoints).copy(), speed, command))

    def export(self, path: str | Path) -> str:
        """The episode as an EpisodeVideo mp4 at `path`."""
        self.writer.release()
        video, frames = EpisodeVideo(path, self.camera, self.fps), self.cv2.VideoCapture(str(self.path))
        for waypoints, speed, command in self.calls:
            ok, frame = frames.read()
            if not ok:
                raise SelfdError(f"{self.path}: {len(self.calls)} frames written, fewer read back")
            video(frame[..., ::-1], waypoints, speed, command)
        frames.release()
        return video.close()


def plot_topdown(result: EpisodeResult, town: Town, path: str | Path, title: str = "") -> str:
    """PNG of the town's roads, the route, the driven path and where it collided."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 6), dpi=100)
    draw_topdown(fig.add_subplot(), result, town, f"{title} {result.outcome}")
    return _save(fig, path)


def plot_failures(failures: list[tuple[str, EpisodeResult]], town: Town, path: str | Path) -> str:
    """One PNG strip of top-down panels, one per (title, failed episode)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4 * len(failures), 4.4), dpi=90)
    for i, (title, result) in enumerate(failures):
        draw_topdown(fig.add_subplot(1, len(failures), i + 1), result, town, title, legend=i == 0)
    fig.tight_layout()
    return _save(fig, path)


def first_failures(results: list[EpisodeResult]) -> dict[str, int]:
    """{failure kind: index of the first episode that failed that way} (FAILURES order)."""
    first: dict[str, int] = {}
    for i, r in enumerate(results):
        if r.failure is not None:
            first.setdefault(r.failure, i)
    return {f: first[f] for f in FAILURES if f in first}


def _save(fig, path: str | Path) -> str:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return str(path)


def draw_topdown(ax, result: EpisodeResult, town: Town, title: str = "", legend: bool = True) -> None:
    """The town's roads, the route, the driven path and where it collided, on `ax`."""
    for line in town.graph.polylines:
        ax.plot(line[:, 0], line[:, 1], color="0.85", lw=6, solid_capstyle="round", zorder=0)
    route, ego = result.route, result.ego
    ax.plot(route[:, 0], route[:, 1], color="tab:blue", lw=2, label="route")
    ax.plot(ego[:, 0], ego[:, 1], color="tab:orange", lw=1.5, label="driven")
    ax.plot(*route[0], "o", color="tab:green", label="start")
    ax.plot(*route[-1], "*", color="tab:red", ms=12, label="goal")
    hits = ego[1:][result.contact[1:] & ~result.contact[:-1]]
    if len(hits):
        ax.plot(hits[:, 0], hits[:, 1], "kx", ms=10, mew=2, label="collision")
    lo, hi = np.minimum(route.min(0), ego[:, :2].min(0)) - 25, np.maximum(route.max(0), ego[:, :2].max(0)) + 25
    ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), aspect="equal", xlabel="x (m)", ylabel="y (m)")
    ax.set_title(f"{title}, RC {result.route_completion:.0f} %".strip(" ,"), fontsize=9)
    if legend:
        ax.legend(loc="best", fontsize=7)
