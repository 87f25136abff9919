"""Argoverse reader: Argoverse 1 tracking logs and Argoverse 2 sensor logs, ring_front_center.

Argoverse 1 (`<log>/`): `poses/city_SE3_egovehicle_<ns>.json` ({"rotation": [w, x, y, z],
"translation": [x, y, z]}, ego -> city), `ring_front_center/ring_front_center_<ns>.jpg`,
`per_sweep_annotations_amodal/tracked_object_labels_<ns>.json` (a list of {"center": {x, y, z},
"rotation": {x, y, z, w}, "length", "width", "track_label_uuid", "label_class"} in the ego
frame of that sweep), `city_info.json` ({"city_name": ...}).
Argoverse 2 (`<log>/`): `city_SE3_egovehicle.feather` (timestamp_ns, qw, qx, qy, qz, tx_m,
ty_m, tz_m), `sensors/cameras/ring_front_center/<ns>.jpg`, `annotations.feather`
(timestamp_ns, track_uuid, category, length_m, width_m, qw..qz, tx_m, ty_m in the ego frame),
the city from `map/log_map_archive_<log>____<CITY>_city_<n>.json`.

Logs are found at most three folders below the root (e.g. `argoverse-tracking/train1/<log>`
or `sensor/train/<log>`). Camera frames (30 Hz / 20 Hz) are thinned to one per
`frame_period` seconds. Argoverse has no weather or time-of-day tags: they come from an
optional CSV (`conditions=`, columns log_id, time_of_day, weather) or are left "unknown".
"""
from __future__ import annotations

import csv
import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.feather as feather
from tqdm import tqdm

from selfd.core.tracks import Horizon, PoseTrack
from selfd.data.adapters.common import (BoxTrack, Episode, Frame, boxes_to_world, episode_samples,
                                        labelled_frames, read_bytes, require_dir, thin_frames,
                                        yaw_from_quaternion)
from selfd.data.schema import DT, K, Sample
from selfd.errors import SelfdError

AV1_VEHICLES = {"VEHICLE", "LARGE_VEHICLE", "BUS", "TRAILER", "EMERGENCY_VEHICLE", "SCHOOL_BUS"}
AV2_VEHICLES = {"REGULAR_VEHICLE", "LARGE_VEHICLE", "BUS", "BOX_TRUCK", "TRUCK", "TRUCK_CAB",
                "VEHICULAR_TRAILER", "SCHOOL_BUS", "ARTICULATED_BUS", "MESSAGE_BOARD_TRAILER"}
AV2_POSE_COLUMNS = ("timestamp_ns", "qw", "qx", "qy", "qz", "tx_m", "ty_m")
AV2_BOX_COLUMNS = ("timestamp_ns", "track_uuid", "category", "length_m", "width_m",
                   "qw", "qx", "qy", "qz", "tx_m", "ty_m")
UNKNOWN = ("unknown", "unknown")


def _kind(log: Path) -> str | None:
    """av2, av1, "no poses" (a log's camera folder without its poses), or None (not a log)."""
    if (log / "city_SE3_egovehicle.feather").is_file():
        return "av2"
    if (log / "poses").is_dir():
        return "av1"
    cameras = (log / "ring_front_center").is_dir() or (log / "sensors" / "cameras").is_dir()
    return "no poses" if cameras else None


def find_logs(root) -> list[Path]:
    root = require_dir(root, "Argoverse")
    logs, level = [], [root]
    for _ in range(4):
        logs += [d for d in level if _kind(d)]
        level = sorted(c for d in level if not _kind(d) for c in d.iterdir() if c.is_dir())
    if not logs:
        raise SelfdError(f"{root}: no Argoverse log (no poses/ or city_SE3_egovehicle.feather) "
                         "within three folders")
    unposed = [log for log in logs if _kind(log) == "no poses"]  # never silently left out
    if unposed:
        raise SelfdError(f"{unposed[0]}: Argoverse log without poses (no poses/ (Argoverse 1) or "
                         "city_SE3_egovehicle.feather (Argoverse 2))")
    return sorted(logs)


def _stamp(path: Path) -> int:
    try:
        return int(path.stem.rsplit("_", 1)[-1])
    except ValueError:
        raise SelfdError(f"{path}: file name does not end in a nanosecond timestamp") from None


def _json(path: Path):
    try:
        return json.loads(read_bytes(path))
    except ValueError as e:
        raise SelfdError(f"{path}: not valid JSON ({e})") from e


def _feather(path: Path, columns) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise SelfdError(f"{path}: missing")
    try:
        table = feather.read_table(path)
    except (pa.ArrowException, OSError) as e:
        raise SelfdError(f"{path}: not a readable feather file ({e})") from e
    missing = [c for c in columns if c not in table.column_names]
    if missing:
        raise SelfdError(f"{path}: missing column(s) {missing}")
    return {c: table.column(c).to_numpy(zero_copy_only=False) for c in columns}


def _av1_pose(path: Path) -> tuple[float, float, float]:
    record = _json(path)
    try:
        w, x, y, z = (float(v) for v in record["rotation"])
        pose = float(record["translation"][0]), float(record["translation"][1]), yaw_from_quaternion(w, x, y, z)
    except (KeyError, TypeError, ValueError, IndexError):
        raise SelfdError(f"{path}: not an Argoverse pose (rotation [w,x,y,z], translation)") from None
    if not np.isfinite(pose).all():
        raise SelfdError(f"{path}: NaN or infinite ego pose")
    return pose


def _av1_episode(log: Path, with_boxes: bool) -> tuple[PoseTrack, list[Frame], BoxTrack | None, str]:
    files = sorted((log / "poses").glob("city_SE3_egovehicle_*.json"))
    if not files:
        raise SelfdError(f"{log / 'poses'}: no city_SE3_egovehicle_<ns>.json poses")
    poses = np.array([_av1_pose(f) for f in files]).reshape(-1, 3)
    track = PoseTrack([_stamp(f) * 1e-9 for f in files], poses[:, :2], poses[:, 2], source=str(log / "poses"))
    frames = [Frame(_stamp(f) * 1e-9, _loader(f), str(f))
              for f in (log / "ring_front_center").glob("ring_front_center_*.jpg")]
    label_dir = log / "per_sweep_annotations_amodal"
    boxes = None
    if with_boxes and label_dir.is_dir():
        labels = sorted(label_dir.glob("tracked_object_labels_*.json"))
        times = [_stamp(f) * 1e-9 for f in labels]
        boxes = BoxTrack(times, [boxes_to_world(_av1_boxes(f), track.pose(t)) for f, t in zip(labels, times)])
    info = log / "city_info.json"
    if not info.is_file():
        raise SelfdError(f"{info}: missing")
    city = _json(info)
    return track, frames, boxes, str(city.get("city_name", "unknown") if isinstance(city, dict) else "unknown")


def _av1_boxes(path: Path) -> dict:
    out = {}
    try:
        for label in _json(path):
            if label["label_class"] in AV1_VEHICLES:
                q = label["rotation"]
                yaw = yaw_from_quaternion(q["w"], q["x"], q["y"], q["z"])
                out[label["track_label_uuid"]] = (label["center"]["x"], label["center"]["y"], yaw,
                                                  label["length"], label["width"])
    except (KeyError, TypeError) as e:
        raise SelfdError(f"{path}: not an Argoverse label list (missing {e})") from None
    return out


def _av2_episode(log: Path, with_boxes: bool) -> tuple[PoseTrack, list[Frame], BoxTrack | None, str]:
    p = _feather(log / "city_SE3_egovehicle.feather", AV2_POSE_COLUMNS)
    yaw = [yaw_from_quaternion(*q) for q in zip(p["qw"], p["qx"], p["qy"], p["qz"])]
    track = PoseTrack(p["timestamp_ns"] * 1e-9, np.stack([p["tx_m"], p["ty_m"]], -1), yaw,
                      source=str(log / "city_SE3_egovehicle.feather"))
    frames = [Frame(_stamp(f) * 1e-9, _loader(f), str(f))
              for f in (log / "sensors" / "cameras" / "ring_front_center").glob("*.jpg")]
    boxes = None
    if with_boxes and (log / "annotations.feather").is_file():
        boxes = _av2_boxes(_feather(log / "annotations.feather", AV2_BOX_COLUMNS), track)
    maps = sorted((log / "map").glob("log_map_archive_*____*_city_*.json"))
    city = maps[0].name.split("____", 1)[1].split("_city_")[0] if maps else "unknown"
    return track, frames, boxes, city


def _av2_boxes(a: dict[str, np.ndarray], track: PoseTrack) -> BoxTrack:
    keep = np.isin(a["category"], list(AV2_VEHICLES))
    times = np.unique(a["timestamp_ns"])
    steps = []
    for stamp in times:
        rows = np.flatnonzero(keep & (a["timestamp_ns"] == stamp))
        local = {str(a["track_uuid"][i]): (a["tx_m"][i], a["ty_m"][i],
                                           yaw_from_quaternion(a["qw"][i], a["qx"][i], a["qy"][i], a["qz"][i]),
                                           a["length_m"][i], a["width_m"][i]) for i in rows}
        steps.append(boxes_to_world(local, track.pose(stamp * 1e-9)))
    return BoxTrack(times * 1e-9, steps)


def _loader(path: Path):
    return lambda: read_bytes(path)


def read_conditions(path) -> dict[str, tuple[str, str]]:
    """log_id -> (time_of_day, weather) from a user CSV with columns log_id, time_of_day, weather."""
    path = Path(path)
    try:
        with path.open(newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as e:
        raise SelfdError(f"{path}: cannot read the conditions CSV ({e.strerror})") from e
    if rows and not {"log_id", "time_of_day", "weather"} <= set(rows[0]):
        raise SelfdError(f"{path}: conditions CSV needs columns log_id, time_of_day, weather")
    return {r["log_id"]: (r["time_of_day"] or "unknown", r["weather"] or "unknown") for r in rows}


def episodes(root, *, frame_period: float | None = 0.5, conditions=None,
             with_boxes: bool = True) -> Iterator[Episode]:
    tags = read_conditions(conditions) if conditions else {}
    for log in tqdm(find_logs(root), desc="Argoverse", unit="log", disable=None):
        read = _av2_episode if _kind(log) == "av2" else _av1_episode
        track, frames, boxes, city = read(log, with_boxes)
        time_of_day, weather = tags.get(log.name, UNKNOWN)
        yield Episode(dataset="argoverse", scene=log.name, city=city, time_of_day=time_of_day,
                      weather=weather, track=track, frames=thin_frames(frames, frame_period), boxes=boxes)


def iter_samples(root, *, split: str = "argoverse", image_size: tuple[int, int], k: int = K,
                 dt: float = DT, command_threshold: float = 2.0, frame_period: float | None = 0.5,
                 conditions=None) -> Iterator[Sample]:
    horizon = Horizon(k, dt, command_threshold)
    for episode in episodes(root, frame_period=frame_period, conditions=conditions):
        yield from episode_samples(episode, split=split, image_size=image_size, horizon=horizon)


def count(root, *, k: int = K, dt: float = DT, frame_period: float | None = 0.5, **_) -> int:
    """Samples iter_samples will yield (reads the poses, decodes no image)."""
    horizon = Horizon(k, dt)
    logs = episodes(root, frame_period=frame_period, with_boxes=False)
    return sum(1 for e in logs for _ in labelled_frames(e, horizon))
