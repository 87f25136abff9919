"""VO estimates for the rows of an unlabelled (video) store.

The mapping from store rows to video time is explicit: the video adapter writes each row's
`scene` = the video's path relative to the folder it read and `timestamp` = seconds into
that video (selfd/data/adapters/video.py). The folder is found from the store's manifest:
`config.root` for `source=video`, the `<store>.videos` folder beside it for `source=web`
(selfd/data/prepare.py), or given explicitly. Each video is read once, from its start to
the last sampled frame's horizon, at its native frame rate (every `step_s` of video time).

Labels come from the VO pose track the way real datasets' labels come from their poses
(selfd.core.tracks): speed from the poses at t -/+ 0.25 s, waypoints = the track at
t + dt*1..K in the ego frame at t, command by the lateral rule on the last waypoint. Where a
video ends before a frame's horizon, the track is held at its end and `complete` is False.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
from tqdm import tqdm

from selfd.core.tracks import Horizon, PoseTrack
from selfd.data.schema import FORWARD, command_from_waypoints, to_ego_frame
from selfd.data.store import Store
from selfd.errors import SelfdError
from selfd.vo.config import VOConfig
from selfd.vo.odometry import video_odometry


@dataclass
class FrameEstimates:
    """Per-row VO estimates, arrays aligned with `rows` (store rows)."""

    rows: np.ndarray  # int64
    speed: np.ndarray  # float32 m/s
    yaw_rate: np.ndarray  # float32 rad/s, + turns left
    waypoints: np.ndarray  # float32 (n, K, 2), ego frame
    command: np.ndarray  # int64 by the lateral rule on the waypoints
    complete: np.ndarray  # bool: the video covers the frame's whole horizon
    valid: np.ndarray  # bool: VO gave a track for the frame's video (else zeros/forward)

    def save(self, folder: Path) -> None:
        """One .npy per array (np.save's bytes depend only on the array: a content digest holds)."""
        folder.mkdir(parents=True, exist_ok=True)
        for f in fields(self):
            np.save(folder / f"{f.name}.npy", getattr(self, f.name))

    @classmethod
    def load(cls, folder: Path) -> FrameEstimates:
        try:
            return cls(**{f.name: np.load(folder / f"{f.name}.npy") for f in fields(cls)})
        except (OSError, ValueError) as exc:
            raise SelfdError(f"{folder}: not a VO estimate ({exc})") from None


def track_labels(track: PoseTrack, t: float, horizon: Horizon) -> tuple[float, float, np.ndarray, int, bool]:
    """(speed, yaw rate, waypoints K x 2, command, complete) of a pose track at time t."""
    steps = horizon.dt * np.arange(1, horizon.k + 1)
    xy, _ = track.at(t + steps)
    waypoints = to_ego_frame(xy, track.pose(t)).astype(np.float32)
    command = command_from_waypoints(waypoints, horizon.command_threshold)
    return track.speed(t), track.yaw_rate(t), waypoints, command, track.covers(t, t + steps[-1])


def video_root(store: Store, root=None) -> Path:
    """The folder the store's frames were read from (see the module docstring)."""
    if root is not None:
        folder = Path(root)
    else:
        source, config = store.manifest.get("source"), store.manifest.get("config") or {}
        if source == "web":
            folder = store.path.with_name(store.path.name + ".videos")
        elif source == "video" and config.get("root"):
            folder = Path(config["root"])
        else:
            raise SelfdError(f"{store.path}: a store of source {source!r} was not read from videos; "
                             "VO needs the video files (give their folder)")
    if not folder.is_dir():
        raise SelfdError(f"{folder}: the videos of {store.path} are not there")
    return folder


def rows_by_video(store: Store, root: Path, rows=None) -> dict[Path, tuple[np.ndarray, np.ndarray]]:
    """{video file: (store rows, timestamps s)} for `rows` (all when None), in store order."""
    rows = np.arange(len(store)) if rows is None else np.asarray(rows, np.int64)
    scenes = store.index["scene"].to_numpy()[rows]
    stamps = store.index["timestamp"].to_numpy(np.float64)[rows]
    out = {}
    for scene in dict.fromkeys(scenes):
        path = root / scene
        if not path.is_file():
            raise SelfdError(f"{path}: video of store rows missing (scene {scene!r} of {store.path})")
        sel = scenes == scene
        out[path] = (rows[sel], stamps[sel])
    return out


def estimate_frames(store: Store, cfg: VOConfig = VOConfig(), horizon: Horizon = Horizon(),
                    root=None, rows=None) -> FrameEstimates:
    """VO speed, yaw rate, future trajectory and command for store rows (all when None)."""
    groups = rows_by_video(store, video_root(store, root), rows)
    parts = []
    for path, (video_rows, stamps) in tqdm(groups.items(), desc="visual odometry", unit="video", disable=None):
        odometry = video_odometry(path, cfg, until_s=float(stamps.max()) + horizon.k * horizon.dt)
        parts.append(_video_estimates(odometry.track, video_rows, stamps, horizon))
    arrays = [np.concatenate(a) for a in zip(*parts)]
    order = np.argsort(arrays[0], kind="stable")  # store order
    return FrameEstimates(*(a[order] for a in arrays))


def _video_estimates(track: PoseTrack | None, rows: np.ndarray, stamps: np.ndarray, horizon: Horizon) -> tuple:
    n = len(rows)
    if track is None:  # no usable geometry in this video
        return (rows, np.zeros(n, np.float32), np.zeros(n, np.float32),
                np.zeros((n, horizon.k, 2), np.float32), np.full(n, FORWARD, np.int64), np.zeros(n, bool),
                np.zeros(n, bool))
    speed, yaw_rate, waypoints, command, complete = zip(*(track_labels(track, t, horizon) for t in stamps))
    return (rows, np.array(speed, np.float32), np.array(yaw_rate, np.float32), np.stack(waypoints),
            np.array(command, np.int64), np.array(complete, bool), np.ones(n, bool))
