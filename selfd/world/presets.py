"""World presets that stand in for the paper's datasets.

Each preset fixes what differs between the real datasets: traffic side, camera rig, city look,
the share of night and rain scenes, driving speed and road layout. Condition shares follow the
paper's Table 7 (scenes per condition); sample counts keep Sec. 4.1's 13K : 11K : 11K : 26K.
Camera FOVs follow the real rigs: nuScenes CAM_FRONT ~64 deg, Argoverse ring_front_center ~69 deg,
Waymo FRONT ~50 deg (horizontal, from their published intrinsics).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from selfd.core.camera import Camera
from selfd.errors import SelfdError


@dataclass(frozen=True)
class Rig:
    """Camera mount; each value is a (low, high) range, sampled per scene (equal bounds = fixed)."""

    fov_deg: tuple[float, float]
    mount_height: tuple[float, float]
    pitch_deg: tuple[float, float]
    lateral_offset: tuple[float, float] = (0.0, 0.0)

    def sample(self, rng: np.random.Generator, width: int, height: int) -> Camera:
        return Camera(width, height, fov_deg=draw(rng, self.fov_deg),
                      mount_height=draw(rng, self.mount_height), pitch_deg=draw(rng, self.pitch_deg),
                      lateral_offset=draw(rng, self.lateral_offset))


def draw(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    """A uniform draw from (low, high); equal bounds are a fixed value and draw nothing."""
    return float(bounds[0] if bounds[0] == bounds[1] else rng.uniform(*bounds))


@dataclass(frozen=True)
class Preset:
    name: str
    city: str  # meta column and the renderer's palette
    handedness: str  # "right" | "left" traffic; "random" per town for web video
    town_style: str  # "grid" | "irregular" | "random"
    rig: Rig
    time_probs: dict = field(default_factory=dict)  # day / dusk / night share of scenes
    weather_probs: dict = field(default_factory=dict)  # clear / cloudy / rain share of scenes
    cruise_speed: tuple[float, float] = (8.0, 10.0)  # m/s, drawn per scene
    traffic: tuple[int, int] = (4, 10)  # moving vehicles per scene
    paper_samples: int = 0  # Sec. 4.1 size; the profile's scale multiplies it
    labelled: bool = True
    scene_seconds: tuple[float, float] = (20.0, 20.0)  # drawn per scene; 20 s like a nuScenes scene
    sample_hz: float = 2.0  # key-frame rate
    towns: int | None = 4  # towns in the train split; None: one per scene
    val_towns: int = 8  # towns of the val split, never seen in training (scenes cycle through them)


PRESETS = {p.name: p for p in [
    Preset("nuscenes_boston", "boston", "right", "grid",
           Rig((64.0, 64.0), (1.51, 1.51), (1.0, 1.0)),
           {"day": 0.93, "dusk": 0.07, "night": 0.0}, {"clear": 0.35, "cloudy": 0.45, "rain": 0.20},
           cruise_speed=(7.0, 9.0), paper_samples=13000),
    Preset("nuscenes_singapore", "singapore", "left", "irregular",
           Rig((64.0, 64.0), (1.51, 1.51), (1.0, 1.0)),
           {"day": 0.68, "dusk": 0.06, "night": 0.26}, {"clear": 0.55, "cloudy": 0.45, "rain": 0.0},
           cruise_speed=(7.5, 9.5), paper_samples=11000),
    Preset("argoverse", "pittsburgh", "right", "grid",
           Rig((69.0, 69.0), (1.65, 1.65), (3.0, 3.0), (0.0, 0.0)),
           {"day": 0.92, "dusk": 0.035, "night": 0.045}, {"clear": 0.6, "cloudy": 0.385, "rain": 0.015},
           cruise_speed=(8.5, 11.0), paper_samples=11000),
    Preset("waymo", "phoenix", "right", "grid",
           Rig((50.0, 50.0), (2.1, 2.1), (0.0, 0.0)),
           {"day": 0.75, "dusk": 0.06, "night": 0.19}, {"clear": 0.74, "cloudy": 0.20, "rain": 0.06},
           cruise_speed=(9.0, 12.0), traffic=(6, 12), paper_samples=26000),
    Preset("web", "web", "random", "random",
           Rig((45.0, 100.0), (1.1, 2.6), (-3.0, 10.0), (-0.6, 0.6)),
           {"day": 0.5, "dusk": 0.2, "night": 0.3}, {"clear": 0.4, "cloudy": 0.35, "rain": 0.25},
           cruise_speed=(5.0, 14.0), traffic=(2, 14), labelled=False, scene_seconds=(20.0, 30.0), towns=None),
]}


def get_preset(name: str) -> Preset:
    if name not in PRESETS:
        raise SelfdError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
    return PRESETS[name]

