"""nuScenes reader: the JSON tables of `<root>/v1.0-*/` and the CAM_FRONT key frames.

Tables read (nuScenes schema field names): scene (log_token, name, description), sample
(scene_token, timestamp), sample_data (sample_token, ego_pose_token, calibrated_sensor_token,
timestamp, is_key_frame, filename), ego_pose (translation, rotation [w, x, y, z]),
calibrated_sensor (sensor_token), sensor (channel), log (location), sample_annotation
(sample_token, instance_token, translation, size [w, l, h], rotation), instance
(category_token), category (name). Timestamps are microseconds.

The ego track of a scene is built from every CAM_FRONT sample_data (key frames and sweeps,
~12 Hz); samples are made at the key frames (2 Hz). Splits follow `log.location`;
night/rain come from `scene.description`; agents are the `vehicle.*` annotations of the key
frame nearest each waypoint time.
"""
from __future__ import annotations

import json
import re
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from tqdm import tqdm

from selfd.core.tracks import Horizon, PoseTrack
from selfd.data.adapters.common import (BoxTrack, Episode, Frame, episode_samples, labelled_frames,
                                        read_bytes, require_dir, yaw_from_quaternion)
from selfd.data.schema import DT, K, Sample
from selfd.errors import SelfdError

FIELDS = {  # table -> the fields this reader uses
    "scene": ("log_token", "name"),
    "sample": ("scene_token", "timestamp"),
    "sample_data": ("sample_token", "ego_pose_token", "calibrated_sensor_token", "timestamp",
                    "is_key_frame", "filename"),
    "ego_pose": ("timestamp", "translation", "rotation"),
    "calibrated_sensor": ("sensor_token",),
    "sensor": ("channel",),
    "log": ("location",),
    "sample_annotation": ("sample_token", "instance_token", "translation", "size", "rotation"),
    "instance": ("category_token",),
    "category": ("name",),
}
CHANNEL = "CAM_FRONT"
SPLITS = {
    "nuscenes_boston": lambda location: location == "boston-seaport",
    "nuscenes_singapore": lambda location: location.startswith("singapore-"),
    "nuscenes": lambda location: True,
}


def find_version_dir(root, version: str | None = None) -> Path:
    root = require_dir(root, "nuScenes")
    if version is not None:
        if not (root / version).is_dir():
            raise SelfdError(f"{root / version}: no such nuScenes version directory")
        return root / version
    found = sorted(p for p in root.glob("v1.0-*") if p.is_dir())
    if len(found) != 1:
        what = "no v1.0-* table directory" if not found else f"several versions {[p.name for p in found]}"
        raise SelfdError(f"{root}: {what} (not a nuScenes root, or pass version=)")
    return found[0]


class Tables:
    """The JSON tables, indexed by token; `get` names the referring file on a dangling token."""

    def __init__(self, version_dir: Path):
        self.dir = version_dir
        self.rows = {name: self._load(name, ("token", *fields)) for name, fields in FIELDS.items()}

    def _load(self, name: str, fields: tuple[str, ...]) -> dict[str, dict]:
        path = self.dir / f"{name}.json"
        if not path.is_file():
            raise SelfdError(f"{path}: missing nuScenes table")
        try:
            records = json.loads(path.read_text())
        except ValueError as e:
            raise SelfdError(f"{path}: not valid JSON ({e})") from e
        if not isinstance(records, list) or not all(isinstance(r, dict) for r in records):
            raise SelfdError(f"{path}: not a nuScenes table (expected a list of records)")
        for r in records:
            missing = [f for f in fields if f not in r]
            if missing:
                raise SelfdError(f"{path}: record {r.get('token')!r} lacks field(s) {missing}")
        return {r["token"]: r for r in records}

    def get(self, table: str, token: str, referrer: str, field: str) -> dict:
        try:
            return self.rows[table][token]
        except (KeyError, TypeError):
            raise SelfdError(f"{self.dir / referrer}.json: {field} {token!r} not found in "
                             f"{table}.json (dangling token)") from None


def _camera_records(tables: Tables) -> dict[str, list[dict]]:
    """CAM_FRONT sample_data records grouped by scene token."""
    by_scene = defaultdict(list)
    for sd in tables.rows["sample_data"].values():
        calib = tables.get("calibrated_sensor", sd["calibrated_sensor_token"], "sample_data",
                           "calibrated_sensor_token")
        sensor = tables.get("sensor", calib["sensor_token"], "calibrated_sensor", "sensor_token")
        if sensor["channel"] == CHANNEL:
            sample = tables.get("sample", sd["sample_token"], "sample_data", "sample_token")
            by_scene[sample["scene_token"]].append(sd)
    return by_scene


def _track(tables: Tables, records: list[dict], scene_name: str) -> PoseTrack:
    t, xy, yaw = [], [], []
    for sd in records:
        pose = tables.get("ego_pose", sd["ego_pose_token"], "sample_data", "ego_pose_token")
        t.append(pose["timestamp"] * 1e-6)
        xy.append(np.asarray(pose["translation"], dtype=np.float64)[:2])
        yaw.append(yaw_from_quaternion(*np.asarray(pose["rotation"], dtype=np.float64)))
    return PoseTrack(t, xy, yaw, source=f"{tables.dir / 'ego_pose'}.json (scene {scene_name})")


def _vehicle_boxes(tables: Tables) -> dict[str, dict[str, tuple]]:
    """sample token -> {instance token: world box} of the vehicle.* annotations."""
    by_sample = defaultdict(dict)
    for ann in tables.rows["sample_annotation"].values():
        instance = tables.get("instance", ann["instance_token"], "sample_annotation", "instance_token")
        category = tables.get("category", instance["category_token"], "instance", "category_token")
        if category["name"].startswith("vehicle."):
            width, length, _ = ann["size"]
            x, y = ann["translation"][:2]
            box = (x, y, yaw_from_quaternion(*ann["rotation"]), length, width)
            by_sample[ann["sample_token"]][ann["instance_token"]] = box
    return by_sample


def _tags(description: str) -> tuple[str, str]:
    """(time_of_day, weather) from words of the description ("train" is not rain)."""
    words = set(re.findall(r"[a-z]+", description.lower()))
    return ("night" if "night" in words else "day"), ("rain" if "rain" in words else "clear")


def episodes(root, *, split: str, version: str | None = None) -> Iterator[Episode]:
    if split not in SPLITS:
        raise SelfdError(f"{root}: unknown nuScenes split {split!r} (one of {sorted(SPLITS)})")
    root = Path(root)
    tables = Tables(find_version_dir(root, version))
    cameras, boxes = _camera_records(tables), _vehicle_boxes(tables)
    samples_by_scene = defaultdict(list)
    for sample in tables.rows["sample"].values():
        samples_by_scene[sample["scene_token"]].append(sample)
    for scene in tqdm(sorted(tables.rows["scene"].values(), key=lambda s: s["name"]),
                      desc=f"nuScenes {split}", unit="scene", disable=None):
        log = tables.get("log", scene["log_token"], "scene", "log_token")
        if not SPLITS[split](log["location"]):
            continue
        records = sorted(cameras[scene["token"]], key=lambda sd: sd["timestamp"])
        keys = sorted(samples_by_scene[scene["token"]], key=lambda s: s["timestamp"])
        night, rain = _tags(scene.get("description", ""))
        yield Episode(
            dataset="nuscenes", scene=scene["name"], city=log["location"], time_of_day=night,
            weather=rain, track=_track(tables, records, scene["name"]),
            frames=[Frame(sd["timestamp"] * 1e-6, _loader(root / sd["filename"]), str(root / sd["filename"]))
                    for sd in records if sd["is_key_frame"]],
            boxes=BoxTrack([s["timestamp"] * 1e-6 for s in keys], [boxes.get(s["token"], {}) for s in keys]))


def _loader(path: Path):
    return lambda: read_bytes(path)


def iter_samples(root, *, split: str, image_size: tuple[int, int], k: int = K, dt: float = DT,
                 command_threshold: float = 2.0, version: str | None = None) -> Iterator[Sample]:
    horizon = Horizon(k, dt, command_threshold)
    for episode in episodes(root, split=split, version=version):
        yield from episode_samples(episode, split=split, image_size=image_size, horizon=horizon,
                                   box_tolerance=dt / 2)


def count(root, *, split: str, k: int = K, dt: float = DT, version: str | None = None, **_) -> int:
    """Samples iter_samples will yield (reads the tables, decodes no image)."""
    horizon = Horizon(k, dt)
    return sum(1 for e in episodes(root, split=split, version=version) for _ in labelled_frames(e, horizon))
