"""Waymo Open Dataset v2 reader: per-component parquet folders, FRONT camera.

Layout: `<root>/<component>/<segment>.parquet` (e.g. `<root>` = `training/`); every file has
the keys `key.segment_context_name` and `key.frame_timestamp_micros`. Columns used (v2 names):

* camera_image: `key.camera_name` (FRONT = 1), `[CameraImageComponent].image` (JPEG bytes);
* vehicle_pose: `[VehiclePoseComponent].world_from_vehicle.transform` (16 floats, row-major
  4x4, vehicle -> world);
* stats: `[StatsComponent].time_of_day` ("Day", "Night", "Dawn/Dusk"),
  `[StatsComponent].weather` ("sunny", "rain"), `[StatsComponent].location` ("location_sf", ...);
* lidar_box (optional folder; agents are None without it): `key.laser_object_id`,
  `[LiDARBoxComponent].box.center.x/.y`, `.box.size.x` (length), `.box.size.y` (width),
  `.box.heading`, `[LiDARBoxComponent].type` (1 = vehicle); boxes in the vehicle frame.

Frames (10 Hz) are thinned to one per `frame_period` seconds.
"""
from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from selfd.core.tracks import Horizon, PoseTrack
from selfd.data.adapters.common import (BoxTrack, Episode, Frame, boxes_to_world, episode_samples,
                                        labelled_frames, require_dir, thin_frames, yaw_from_matrix)
from selfd.data.schema import DT, K, Sample
from selfd.errors import SelfdError

TS, CAMERA = "key.frame_timestamp_micros", "key.camera_name"
FRONT = 1
IMAGE = "[CameraImageComponent].image"
POSE = "[VehiclePoseComponent].world_from_vehicle.transform"
STATS = ("[StatsComponent].time_of_day", "[StatsComponent].weather", "[StatsComponent].location")
BOX = "[LiDARBoxComponent]."
BOX_COLUMNS = (TS, "key.laser_object_id", BOX + "type", BOX + "box.center.x", BOX + "box.center.y",
               BOX + "box.heading", BOX + "box.size.x", BOX + "box.size.y")
VEHICLE = 1
TIMES_OF_DAY = {"day": "day", "night": "night", "dawn/dusk": "dusk"}
WEATHERS = {"sunny": "clear", "rain": "rain"}


def segments(root) -> list[str]:
    root = require_dir(root, "Waymo v2")
    if not (root / "camera_image").is_dir():
        raise SelfdError(f"{root}: no camera_image/ folder (not a Waymo v2 split root)")
    names = sorted(p.stem for p in (root / "camera_image").glob("*.parquet"))
    if not names:
        raise SelfdError(f"{root / 'camera_image'}: no <segment>.parquet files")
    return names


def _read(root: Path, component: str, segment: str, columns, filters=None) -> pa.Table:
    path = root / component / f"{segment}.parquet"
    if not path.is_file():
        raise SelfdError(f"{path}: missing Waymo {component} component for segment {segment}")
    try:
        names = pq.read_schema(path).names
        missing = [c for c in columns if c not in names]
        if missing:
            raise SelfdError(f"{path}: missing column(s) {missing}")
        return pq.read_table(path, columns=list(columns), filters=filters)
    except (pa.ArrowException, OSError) as e:
        raise SelfdError(f"{path}: not a readable parquet file ({e})") from e


def _track(root: Path, segment: str) -> PoseTrack:
    table = _read(root, "vehicle_pose", segment, (TS, POSE))
    source = str(root / "vehicle_pose" / f"{segment}.parquet")
    matrices = [np.full(16, np.nan) if m is None or len(m) != 16 else np.asarray(m, dtype=np.float64)
                for m in table.column(POSE).to_pylist()]
    matrices = np.stack(matrices).reshape(-1, 4, 4) if matrices else np.zeros((0, 4, 4))
    yaw = [yaw_from_matrix(m) for m in matrices]
    return PoseTrack(table.column(TS).to_numpy() * 1e-6, matrices[:, :2, 3], yaw, source=source)


def _frames(root: Path, segment: str, with_images: bool) -> list[Frame]:
    """FRONT frames; without images (for counting) only the timestamps are read."""
    columns = (TS, CAMERA, IMAGE) if with_images else (TS, CAMERA)
    table = _read(root, "camera_image", segment, columns, filters=[(CAMERA, "=", FRONT)])
    images = table.column(IMAGE) if with_images else None
    path = root / "camera_image" / f"{segment}.parquet"
    return [Frame(ts * 1e-6, _loader(images, i, path), f"{path} (FRONT image at {ts} us)")
            for i, ts in enumerate(table.column(TS).to_pylist())]


def _loader(images: pa.ChunkedArray | None, i: int, path: Path):
    def load() -> bytes:
        if images is None:
            raise SelfdError(f"{path}: images were not read (episodes(with_images=False))")
        return images[i].as_py() or b""
    return load


def _tags(root: Path, segment: str) -> tuple[str, str, str]:
    table = _read(root, "stats", segment, STATS)
    if table.num_rows == 0:
        raise SelfdError(f"{root / 'stats' / segment}.parquet: no rows")
    time_of_day, weather, location = (str(table.column(c)[0].as_py() or "") for c in STATS)
    return (TIMES_OF_DAY.get(time_of_day.lower(), "unknown"), WEATHERS.get(weather.lower(), "unknown"),
            location.removeprefix("location_") or "unknown")


def _boxes(root: Path, segment: str, track: PoseTrack) -> BoxTrack | None:
    if not (root / "lidar_box").is_dir():
        return None
    table = _read(root, "lidar_box", segment, BOX_COLUMNS, filters=[(BOX + "type", "=", VEHICLE)])
    a = {c: table.column(c).to_numpy(zero_copy_only=False) for c in BOX_COLUMNS}
    times = np.unique(a[TS])
    steps = []
    for stamp in times:
        rows = np.flatnonzero(a[TS] == stamp)
        local = {str(a["key.laser_object_id"][i]): tuple(float(a[c][i]) for c in BOX_COLUMNS[3:])
                 for i in rows}
        steps.append(boxes_to_world(local, track.pose(stamp * 1e-6)))
    return BoxTrack(times * 1e-6, steps)


def episodes(root, *, frame_period: float | None = 0.5, with_images: bool = True) -> Iterator[Episode]:
    root = Path(root)
    for segment in tqdm(segments(root), desc="Waymo", unit="segment", disable=None):
        track = _track(root, segment)
        time_of_day, weather, city = _tags(root, segment)
        yield Episode(dataset="waymo", scene=segment, city=city, time_of_day=time_of_day,
                      weather=weather, track=track,
                      frames=thin_frames(_frames(root, segment, with_images), frame_period),
                      boxes=_boxes(root, segment, track) if with_images else None)


def iter_samples(root, *, split: str = "waymo", image_size: tuple[int, int], k: int = K, dt: float = DT,
                 command_threshold: float = 2.0, frame_period: float | None = 0.5) -> Iterator[Sample]:
    horizon = Horizon(k, dt, command_threshold)
    for episode in episodes(root, frame_period=frame_period):
        yield from episode_samples(episode, split=split, image_size=image_size, horizon=horizon)


def count(root, *, k: int = K, dt: float = DT, frame_period: float | None = 0.5, **_) -> int:
    """Samples iter_samples will yield (reads timestamps and poses, no image bytes)."""
    horizon = Horizon(k, dt)
    logs = episodes(root, frame_period=frame_period, with_images=False)
    return sum(1 for e in logs for _ in labelled_frames(e, horizon))
