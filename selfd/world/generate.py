"""Render a world preset into Samples: scenes of expert driving, each with its own town,
conditions and (for web video) camera rig, sampled at the preset's key-frame rate.

Waypoints are the expert's actual future positions in the current ego frame; the command is
the route planner's; agents are every other vehicle (moving and parked) at the waypoint times.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import lru_cache
from multiprocessing import get_context
from typing import Iterator

import numpy as np
from tqdm import tqdm

from selfd.core.camera import Camera
from selfd.data.schema import DT, K, Sample, to_ego_frame
from selfd.errors import SelfdError
from selfd.world.appearance import TIMES, Appearance, get_palette, paint_boxes, random_appearance
from selfd.world.presets import Preset, draw, get_preset
from selfd.world.render import Renderer
from selfd.world.scene import VEHICLE, Boxes
from selfd.world.town import Town, TownConfig, make_town
from selfd.world.traffic import DriverProfile, Episode, simulate

SPLITS = ("train", "val")
WARMUP_S = 2.0  # skip the ego's start from standstill
AGENT_RANGE = 60.0  # metres: agents farther than this at every future step are dropped
SIM_DT = 0.1
# Val splits keep every 5th key frame (8 of a 20 s scene's 40, 2.5 s apart): a scene's frames are
# correlated, so evaluation power comes from scenes, and subsampled frames keep most of it cheaply.
EVAL_STRIDE = 5


@dataclass(frozen=True)
class SplitSpec:
    preset: str
    split: str = "train"
    samples: int = 1000
    image_size: tuple[int, int] = (200, 112)  # W, H
    seed: int = 0
    # every scene this long; None: drawn from the preset's scene_seconds (the smoke profile's
    # short web clips, selfd/world/webvideo.py). The other draws are the same either way.
    scene_seconds: float | None = None
    # every scene at this time of day (None: the preset's shares). A relit twin of a split: the
    # same scenes, towns, traffic, weather and rig, so day and night compare scene by scene.
    time_of_day: str | None = None

    def check(self) -> Preset:
        preset = get_preset(self.preset)
        if self.time_of_day not in (None, *TIMES):
            raise SelfdError(f"unknown time_of_day {self.time_of_day!r}; known: {', '.join(TIMES)}")
        if self.split not in SPLITS:
            raise SelfdError(f"unknown split {self.split!r} for preset {self.preset}; known: {SPLITS}")
        if self.samples < 1:
            raise SelfdError(f"samples must be >= 1, got {self.samples}")
        if min(self.image_size) < 16:
            raise SelfdError(f"image size {self.image_size} too small (need >= 16 x 16)")
        return preset

    @property
    def stride(self) -> int:
        """Key frames per kept frame: val splits keep 1 in EVAL_STRIDE (power comes from scenes)."""
        return EVAL_STRIDE if self.split == "val" else 1

    @property
    def frames_per_scene(self) -> int:
        p = get_preset(self.preset)
        seconds = p.scene_seconds[0] if self.scene_seconds is None else self.scene_seconds
        return len(frame_steps(p, seconds=seconds, stride=self.stride))

    @property
    def scenes(self) -> int:
        return -(-self.samples // self.frames_per_scene)


def stable_seed(*parts) -> int:
    """A seed from names and numbers that does not depend on Python's hash salt."""
    return int.from_bytes(hashlib.sha256(repr(parts).encode()).digest()[:8], "little")


def town_config(preset: Preset, seed: int) -> TownConfig:
    rng = np.random.default_rng(seed)
    style = preset.town_style if preset.town_style != "random" else str(rng.choice(["grid", "irregular"]))
    side = preset.handedness if preset.handedness != "random" else str(rng.choice(["right", "left"]))
    return TownConfig(seed=seed, style=style, handedness=side, blocks=(4, 4))


def town_index(spec: SplitSpec, scene: int) -> int:
    """The split's town a scene drives in: scenes cycle through the split's towns."""
    preset = get_preset(spec.preset)
    towns = preset.val_towns if spec.split == "val" else preset.towns
    return scene if towns is None else scene % towns


def town_seed(spec: SplitSpec, index: int) -> int:
    return stable_seed(spec.preset, spec.split, index, spec.seed)


def make_split_town(spec: SplitSpec, index: int) -> Town:
    return _split_town(spec.preset, spec.split, index, spec.seed)


@lru_cache(maxsize=12)  # a split's scenes cycle through a few towns: build each once per process
def _split_town(preset: str, split: str, index: int, seed: int) -> Town:
    return make_town(town_config(get_preset(preset), town_seed(SplitSpec(preset, split, seed=seed), index)))


def stratified(probs: dict[str, float], u: float) -> str:
    """The condition whose share of the cumulative distribution holds u in [0, 1)."""
    keys = list(probs)
    cdf = np.cumsum([probs[k] for k in keys]) / sum(probs.values())
    return keys[min(int(np.searchsorted(cdf, u, side="right")), len(keys) - 1)]


def scene_conditions(spec: SplitSpec, scene: int) -> tuple[str, str]:
    """Time of day and weather of a scene, drawn as two Weyl sequences (golden ratio, sqrt 2)
    from random offsets: each scene's condition follows the preset's shares, and any run of n
    scenes holds each condition n x share times to within a scene or two, so even a 60-scene
    val split has its expected night and rain subsets, and a longer run extends a shorter one."""
    preset = get_preset(spec.preset)
    offset = np.random.default_rng(stable_seed(spec.preset, spec.split, "conditions", spec.seed)).random(2)
    u = (offset + scene * np.array([0.6180339887498949, 0.4142135623730951])) % 1.0
    return (stratified(preset.time_probs or {"day": 1.0}, u[0]),
            stratified(preset.weather_probs or {"clear": 1.0}, u[1]))


@dataclass(frozen=True)
class SceneLook:
    """What a scene draws before its town is built and its traffic simulated (cheap to draw)."""

    seconds: float  # length of the scene's driving
    appearance: Appearance
    camera: Camera
    town: int  # index of its town in the split
    handedness: str
    render_seed: int


def draw_look(spec: SplitSpec, scene: int) -> SceneLook:
    """A scene's length, conditions, city palette and camera rig (deterministic)."""
    preset = get_preset(spec.preset)
    rng = np.random.default_rng(stable_seed(spec.preset, spec.split, "look", scene, spec.seed))
    seconds = draw(rng, preset.scene_seconds)  # drawn even when set: the later draws stay the same
    seconds = seconds if spec.scene_seconds is None else float(spec.scene_seconds)
    time, weather = scene_conditions(spec, scene)
    time = spec.time_of_day or time  # the draws below do not depend on it
    app = random_appearance(rng, {time: 1.0}, {weather: 1.0}, get_palette(preset.city, rng))
    camera = preset.rig.sample(rng, *spec.image_size)
    index = town_index(spec, scene)
    return SceneLook(seconds, app, camera, index, town_config(preset, town_seed(spec, index)).handedness,
                     int(rng.integers(2**31)))


def simulate_scene(spec: SplitSpec, scene: int, town: Town, seconds: float
                   ) -> tuple[Episode, np.random.Generator]:
    preset = get_preset(spec.preset)
    rng = np.random.default_rng(stable_seed(spec.preset, spec.split, "scene", scene, spec.seed))
    profile = DriverProfile(cruise=float(rng.uniform(*preset.cruise_speed)))
    n_traffic = int(rng.integers(preset.traffic[0], preset.traffic[1] + 1))
    return simulate(town, profile, WARMUP_S + seconds + K * DT + SIM_DT, n_traffic, rng, dt=SIM_DT), rng


def frame_steps(preset: Preset, fps: float | None = None, seconds: float | None = None,
                stride: int = 1) -> np.ndarray:
    """Simulation step of every sampled frame of a scene (every stride-th, of `seconds`:
    default the preset's shortest scene)."""
    hz = fps or preset.sample_hz
    seconds = preset.scene_seconds[0] if seconds is None else seconds
    times = WARMUP_S + np.arange(0, int(round(seconds * hz)), stride) / hz
    return np.round(times / SIM_DT).astype(int)


def moving_boxes(ep: Episode, step: int) -> Boxes:
    o = ep.others[step]
    size = np.column_stack([o[:, 3], o[:, 4], ep.others_height]).astype(np.float32)
    return Boxes(o[:, :2].astype(np.float32), o[:, 2].astype(np.float32), size,
                 np.full(len(o), VEHICLE, np.int8), ep.others_color.astype(np.uint8))


def future_agents(ep: Episode, step: int, parked: Boxes) -> np.ndarray:
    """Other vehicles' boxes (K x N x 5) at the waypoint times, in the frame's ego frame."""
    pose = tuple(ep.ego[step, :3])
    stride = int(round(DT / SIM_DT))
    moving = ep.others[step + stride * np.arange(1, K + 1)]  # K x N x 5
    still = np.concatenate([parked.xy, parked.yaw[:, None], parked.size[:, :2]], 1)
    boxes = np.concatenate([moving, np.broadcast_to(still, (K, *still.shape))], 1).astype(np.float64)
    boxes[..., :2] = to_ego_frame(boxes[..., :2], pose)
    boxes[..., 2] -= pose[2]
    near = (np.hypot(boxes[..., 0], boxes[..., 1]) < AGENT_RANGE).any(0)
    return boxes[:, near].astype(np.float32)


def waypoints(ep: Episode, step: int) -> np.ndarray:
    stride = int(round(DT / SIM_DT))
    future = ep.ego[step + stride * np.arange(1, K + 1), :2]
    return to_ego_frame(future, tuple(ep.ego[step, :3])).astype(np.float32)


@dataclass
class SceneView:
    """Everything needed to render one scene's frames."""

    town: Town
    episode: Episode
    look: SceneLook
    renderer: Renderer
    static: Boxes  # the town's boxes painted in the city palette
    rng: np.random.Generator  # draws rain and sensor noise, frame by frame

    @property
    def appearance(self) -> Appearance:
        return self.look.appearance

    @property
    def camera(self) -> Camera:
        return self.look.camera

    def frame(self, step: int) -> np.ndarray:
        boxes = Boxes.concat([self.static, moving_boxes(self.episode, step)])
        return self.renderer.render(tuple(self.episode.ego[step, :3]), boxes, self.town.lights,
                                    self.appearance, self.rng)


def setup_scene(spec: SplitSpec, scene: int) -> SceneView:
    """Town, expert episode, conditions and camera of one scene (deterministic)."""
    look = draw_look(spec, scene)
    town = make_split_town(spec, look.town)
    ep, rng = simulate_scene(spec, scene, town, look.seconds)
    renderer = Renderer(look.camera, town.ground, seed=look.render_seed)
    return SceneView(town, ep, look, renderer, paint_boxes(town.boxes, look.appearance.palette, rng), rng)


def render_scene(spec: SplitSpec, scene: int) -> list[Sample]:
    """The samples of one scene: its key frames (every spec.stride-th)."""
    preset = get_preset(spec.preset)
    view = setup_scene(spec, scene)
    ep, app = view.episode, view.appearance
    meta = dict(dataset=spec.preset, split=spec.split, scene=f"{spec.preset}-{spec.split}-{scene:05d}",
                city=preset.city, time_of_day=app.time_of_day, weather=app.weather)
    steps = frame_steps(preset, seconds=view.look.seconds, stride=spec.stride)
    return [Sample(view.frame(step), float(ep.ego[step, 3]), int(ep.command[step]),
                   waypoints(ep, step) if preset.labelled else None,
                   dict(meta, frame=j, timestamp=float(ep.t[step]), labelled=preset.labelled),
                   future_agents(ep, step, view.town.parked))
            for j, step in enumerate(steps)]


def _render_star(args: tuple[SplitSpec, int]) -> list[Sample]:
    return render_scene(*args)


def iter_samples(spec: SplitSpec, workers: int = 1) -> Iterator[Sample]:
    """Samples of a split in scene order (identical for any number of workers)."""
    spec.check()
    jobs = [(spec, s) for s in range(spec.scenes)]
    bar = tqdm(total=spec.samples, desc=f"render {spec.preset}/{spec.split}", unit="frame", disable=None)
    emitted = 0
    with get_context("fork").Pool(workers) if workers > 1 else _Serial() as pool:
        for samples in pool.imap(_render_star, jobs):
            for s in samples[: spec.samples - emitted]:
                emitted += 1
                bar.update()
                yield s
        pool.close()  # let the workers exit on their own: Pool.__exit__'s terminate() once hung
        pool.join()   # 15 min on a worker blocked on the task queue's lock (laptop Table 7)
    bar.close()


class _Serial:
    """Pool stand-in for workers=1 (no processes: easier to debug and profile)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    @staticmethod
    def imap(fn, jobs):
        return map(fn, jobs)

    def close(self) -> None:
        pass

    join = close

