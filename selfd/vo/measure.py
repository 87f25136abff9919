"""How wrong the VO is: its labels against the world's ground truth on rendered web video.

Each rendered web video has `<name>.truth.npz` beside it (selfd/world/webvideo.py): the expert's
poses at every video frame. Truth labels are computed from those poses by the same function
as the VO labels (`track_labels`), at `fps` frames per second of video whose horizon is covered.

    selfd-measure-vo videos=data/web.videos [hfov_deg=65 camera_height=1.5 fps=2]   (selfd/cli/measure.py)

Measured with this code on the web preset, WebSpec(hours=1/3, seed=0, image_size=(200, 112)):
10 videos of 120 s at 10 fps, 2 350 frames at 2 fps (4 day, 2 dusk, 4 night videos). The web
rigs draw HFOV 45-100 deg, height 1.1-2.6 m, pitch -3..10 deg; the default VOConfig assumes
65 deg and 1.5 m. Mean true speed 5.7 m/s; "forward" is 54 % of the true commands.
                      speed MAE  bias    yaw-rate MAE  ADE     FDE     command acc.
    assumed camera    1.67 m/s   -0.79   0.073 rad/s   2.33 m  3.75 m  0.84
    true camera       1.44 m/s   -0.43   0.065 rad/s   2.15 m  3.55 m  0.83
By time of day (assumed camera): day 1.01 m/s / ADE 1.45 m, dusk 0.91 / 1.32, night 2.71 / 3.72.
Night is the main failure (the lit road is the headlight pool, textured only by sensor noise);
knowing the camera helps less than expected because tracking on the weakly textured road at
200 px width is the larger error. It is noisy, as the paper found VO on web video to be.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from selfd.core.tracks import Horizon, PoseTrack
from selfd.data.schema import FORWARD
from selfd.errors import SelfdError
from selfd.vo.frames import track_labels
from selfd.vo.config import VOConfig
from selfd.vo.odometry import video_odometry
from selfd.world.webvideo import TRUTH_SUFFIX


@dataclass
class VOError:
    frames: int
    videos: int
    speed_mae: float  # m/s
    speed_bias: float  # m/s, VO - truth
    true_speed: float  # mean true speed, m/s
    yaw_rate_mae: float  # rad/s
    ade: float  # m
    fde: float  # m
    command_accuracy: float  # VO command vs the lateral rule on the true trajectory
    forward_share: float  # share of true "forward" commands (the majority-class accuracy)
    by_time_of_day: dict  # {day|dusk|night: {"frames", "speed_mae", "ade"}}


def truth_track(path: Path) -> tuple[PoseTrack, dict]:
    """The expert's pose track of a rendered web video, its camera and time of day (`<name>.truth.npz`)."""
    file = path.with_suffix(TRUTH_SUFFIX)
    try:
        truth = np.load(file)
        t, ego = truth["t"], truth["ego"]
        camera = {k: float(truth[k]) for k in ("fov_deg", "mount_height", "pitch_deg")}
        camera["time_of_day"] = str(truth["time_of_day"])
    except (OSError, KeyError, ValueError) as e:
        raise SelfdError(f"{file}: missing or not a web-video truth file ({e.__class__.__name__})") from e
    return PoseTrack(t, ego[:, :2], ego[:, 2], source=str(file)), camera


def _video_rows(path: Path, cfg: VOConfig, fps: float, horizon: Horizon, true_camera: bool) -> list[tuple]:
    truth, camera = truth_track(path)
    if true_camera:
        cfg = replace(cfg, hfov_deg=camera["fov_deg"], camera_height=camera["mount_height"])
    track = video_odometry(path, cfg).track
    times = np.arange(0.0, truth.t[-1] - horizon.k * horizon.dt, 1.0 / fps)
    if track is None:
        raise SelfdError(f"{path}: VO found no usable geometry in this video")
    rows = []
    for t in times:
        v, w, wp, c, _ = track_labels(track, t, horizon)
        tv, tw, twp, tc, _ = track_labels(truth, t, horizon)
        err = np.linalg.norm(wp - twp, axis=1)
        rows.append((v - tv, abs(w - tw), err.mean(), err[-1], c == tc, tc == FORWARD, tv, camera["time_of_day"]))
    return rows


def measure_vo(videos, cfg: VOConfig = VOConfig(), fps: float = 2.0, horizon: Horizon = Horizon(),
               true_camera: bool = False, max_videos: int | None = None) -> VOError:
    """VO error over the rendered web videos in `videos` (those with a truth file)."""
    files = sorted(p for p in Path(videos).glob("*.mp4") if p.with_suffix(TRUTH_SUFFIX).is_file())
    if not files:
        raise SelfdError(f"{videos}: no rendered web videos with {TRUTH_SUFFIX} files")
    files = files[:max_videos]
    rows = [r for f in tqdm(files, desc="measure VO", unit="video", disable=None)
            for r in _video_rows(f, cfg, fps, horizon, true_camera)]
    a = np.array([r[:7] for r in rows], np.float64)
    times = np.array([r[7] for r in rows])
    split = {str(tod): {"frames": int((times == tod).sum()), "speed_mae": float(np.abs(a[times == tod, 0]).mean()),
                   "ade": float(a[times == tod, 2].mean())} for tod in sorted(set(times))}
    return VOError(len(a), len(files), float(np.abs(a[:, 0]).mean()), float(a[:, 0].mean()),
                   float(a[:, 6].mean()), float(a[:, 1].mean()), float(a[:, 2].mean()), float(a[:, 3].mean()),
                   float(a[:, 4].mean()), float(a[:, 5].mean()), split)


if __name__ == "__main__":  # the command moved to the top floor (selfd/cli/)
    raise SystemExit("error: this command is now selfd-measure-vo (python -m selfd.cli.measure)")
