"""What the real-data adapters share: episodes, labels from poses, agent boxes, JPEGs.

An adapter turns its on-disk format into `Episode`s (one drive: a pose track, candidate
camera frames, optional world-frame vehicle boxes, scene tags); `episode_samples` turns an
episode into `Sample`s the same way for every dataset:

* poses come from the episode's `PoseTrack` (selfd/core/tracks.py, which VO's labels share):
  interpolated linearly in time, yaw by unwrapped-angle interpolation;
* waypoints = ego positions at t + dt*1..K in the ego frame at t; a frame whose horizon is not
  covered by poses is skipped (no extrapolation);
* speed = distance between the poses at t -/+ 0.25 s (clipped to the track) over the time;
* agents = vehicle boxes at the label time nearest t + dt*i (within `box_tolerance`), K x N x 5
  in the ego frame at t; NaN where a vehicle is not seen at a step.
"""
from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from selfd.core.tracks import TIME_EPS, Horizon, PoseTrack
from selfd.data.schema import FORWARD, META_COLUMNS, Sample, command_from_waypoints, to_ego_frame
from selfd.errors import SelfdError

Box = tuple[float, float, float, float, float]  # x, y, yaw, length, width (AGENT_FIELDS)


def yaw_from_quaternion(w: float, x: float, y: float, z: float) -> float:
    """Heading about z of a [w, x, y, z] rotation."""
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def yaw_from_matrix(rotation: np.ndarray) -> float:
    """Heading about z of a 3x3 (or 4x4) rotation matrix."""
    return float(np.arctan2(rotation[1, 0], rotation[0, 0]))


@dataclass
class BoxTrack:
    """Vehicle boxes in the world frame at label times: boxes[i] maps a track id to a Box."""

    times: np.ndarray
    boxes: list[dict[str, Box]]

    def __post_init__(self):
        self.times = np.asarray(self.times, dtype=np.float64)

    def near(self, t: float, tolerance: float) -> dict[str, Box]:
        if len(self.times) == 0:
            return {}
        i = int(np.argmin(np.abs(self.times - t)))
        return self.boxes[i] if abs(self.times[i] - t) <= tolerance else {}


def boxes_to_world(local: dict[str, Box], pose: tuple[float, float, float]) -> dict[str, Box]:
    """Boxes given in the ego frame of `pose` -> the world frame."""
    x0, y0, yaw0 = pose
    c, s = np.cos(yaw0), np.sin(yaw0)
    return {key: (x0 + c * x - s * y, y0 + s * x + c * y, yaw0 + yaw, length, width)
            for key, (x, y, yaw, length, width) in local.items()}


def future_agents(boxes: BoxTrack, pose, times, tolerance: float) -> np.ndarray:
    """K x N x 5 boxes of every vehicle seen at any of `times`, in the ego frame of `pose`."""
    steps = [boxes.near(t, tolerance) for t in times]
    ids = list(dict.fromkeys(key for step in steps for key in step))  # first-seen order
    out = np.full((len(times), len(ids), 5), np.nan, dtype=np.float32)
    for i, step in enumerate(steps):
        for j, key in enumerate(ids):
            if key in step:
                x, y, yaw, length, width = step[key]
                ex, ey = to_ego_frame(np.array([x, y]), pose)
                rel = (yaw - pose[2] + np.pi) % (2 * np.pi) - np.pi
                out[i, j] = (ex, ey, rel, length, width)
    return out


@dataclass
class Frame:
    """A candidate camera frame: its time (s), a loader of its JPEG bytes, a name for errors."""

    t: float
    load: Callable[[], bytes]
    name: str


@dataclass
class Episode:
    """One drive of a dataset, ready to label."""

    dataset: str
    scene: str
    city: str
    time_of_day: str
    weather: str
    track: PoseTrack
    frames: list[Frame]
    boxes: BoxTrack | None = None


def thin_frames(frames: list[Frame], period: float | None) -> list[Frame]:
    """Keep frames at least `period` seconds apart (all of them when period is falsy)."""
    if not period:
        return frames
    kept: list[Frame] = []
    for frame in sorted(frames, key=lambda f: f.t):
        if not kept or frame.t >= kept[-1].t + period - TIME_EPS:
            kept.append(frame)
    return kept


def labelled_frames(episode: Episode, horizon: Horizon) -> Iterator[tuple[int, Frame, np.ndarray]]:
    """(index in the episode, frame, waypoint times) for frames whose horizon poses cover."""
    steps = horizon.dt * np.arange(1, horizon.k + 1)
    for index, frame in enumerate(episode.frames):
        if episode.track.covers(frame.t, frame.t + steps[-1]):
            yield index, frame, frame.t + steps


def episode_samples(episode: Episode, *, split: str, image_size: tuple[int, int],
                    horizon: Horizon, box_tolerance: float = 0.25) -> Iterator[Sample]:
    frames = list(labelled_frames(episode, horizon))
    # cv2.imdecode releases the GIL: decoding a scene's frames on threads uses every core
    images = _DECODERS.map(lambda f: decode_jpeg(f[1].load(), f[1].name, image_size), frames)
    for (index, frame, times), image in zip(frames, images):
        pose = episode.track.pose(frame.t)
        xy, _ = episode.track.at(times)
        waypoints = to_ego_frame(xy, pose).astype(np.float32)
        agents = (None if episode.boxes is None
                  else future_agents(episode.boxes, pose, times, box_tolerance))
        meta = make_meta(episode.dataset, split, episode.scene, index, frame.t, episode.city,
                         episode.time_of_day, episode.weather, labelled=True)
        yield Sample(image=image, speed=episode.track.speed(frame.t),
                     command=command_from_waypoints(waypoints, horizon.command_threshold),
                     waypoints=waypoints, meta=meta, agents=agents)


_DECODERS = ThreadPoolExecutor(max_workers=os.cpu_count() or 1, thread_name_prefix="jpeg")


def unlabelled_sample(image: np.ndarray, meta: dict) -> Sample:
    return Sample(image=image, speed=0.0, command=FORWARD, waypoints=None, meta=meta)


def make_meta(dataset, split, scene, frame, timestamp, city, time_of_day, weather, *, labelled) -> dict:
    values = (dataset, split, scene, frame, timestamp, city, time_of_day, weather, labelled)
    return dict(zip(META_COLUMNS, values, strict=True))


# --- images ---------------------------------------------------------------------------------

_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
_REDUCED = ((8, cv2.IMREAD_REDUCED_COLOR_8), (4, cv2.IMREAD_REDUCED_COLOR_4),
            (2, cv2.IMREAD_REDUCED_COLOR_2))


def jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from the JPEG frame header, None if not found."""
    i = 2
    while i + 9 < len(data) and data[i] == 0xFF:
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in _SOF:
            return int.from_bytes(data[i + 7:i + 9], "big"), int.from_bytes(data[i + 5:i + 7], "big")
        i += 2 + int.from_bytes(data[i + 2:i + 4], "big")
    return None


def decode_jpeg(data: bytes, name: str, image_size: tuple[int, int]) -> np.ndarray:
    """JPEG bytes -> RGB uint8 at image_size (W, H), decoding at 1/2, 1/4 or 1/8 scale when
    that still covers image_size (libjpeg's DCT scaling, much faster), then INTER_AREA."""
    if len(data) < 4 or data[:2] != b"\xff\xd8":
        raise SelfdError(f"{name}: not a JPEG file (no start-of-image marker)")
    if data.rstrip(b"\x00")[-2:] != b"\xff\xd9":
        raise SelfdError(f"{name}: truncated JPEG (no end-of-image marker)")
    size, flag = jpeg_size(data), cv2.IMREAD_COLOR
    if size is not None:
        flag = next((f for s, f in _REDUCED
                     if size[0] >= s * image_size[0] and size[1] >= s * image_size[1]), flag)
    image = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
    if image is None:
        raise SelfdError(f"{name}: corrupt JPEG (cannot be decoded)")
    return bgr_to_sample_image(image, image_size)


def bgr_to_sample_image(image: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    width, height = int(image_size[0]), int(image_size[1])
    if image.shape[1] != width or image.shape[0] != height:
        image = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def read_bytes(path: Path) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as e:
        raise SelfdError(f"{path}: cannot read ({e.strerror or e})") from e


def require_dir(root, what: str) -> Path:
    root = Path(root)
    if not root.is_dir():
        raise SelfdError(f"{root}: not a directory (expected the {what} root)")
    return root


def listing(root) -> tuple[int, str]:
    """(count, sha256 of the sorted "relative/path<TAB>size" lines) of the files under root: what
    a store records of the inputs it was read from (a dangling link counts with size -1)."""
    root = require_dir(root, "dataset")
    lines = []
    for folder, _, files in os.walk(root, followlinks=True):
        for name in files:
            path = Path(folder, name)
            try:
                size = path.stat().st_size
            except OSError:
                size = -1
            lines.append(f"{path.relative_to(root).as_posix()}\t{size}")
    lines.sort()
    return len(lines), hashlib.sha256("\n".join(lines).encode()).hexdigest()
