"""The `web` preset as real web video: mp4 files written with OpenCV's VideoWriter, read back
later by the same video adapter a user's own folder of driving videos goes through.

The set is many short clips (20-30 s each, like the web's short driving videos), each its own
town, traffic side, conditions and camera rig, drawn per clip from the web preset. Clip i is
the same for every `hours` (its draws depend only on i and the seed), and clips are added until
the driving reaches hours x seconds_per_hour, so a larger `hours` is a superset of a smaller
one. Beside each video a `<name>.truth.npz` keeps the expert's trajectory (for measuring visual
odometry, never for training). `seconds_per_hour` scales how much driving one nominal hour
stands for (3600 = real time; the laptop profile renders less and says so). `clip_seconds`
makes every clip that long instead (the smoke profile's few-second clips); a clip's other draws
(town, conditions, rig) do not depend on it.
"""
from __future__ import annotations

import json
import os
import shutil
import uuid
from dataclasses import asdict, dataclass
from functools import cached_property
from multiprocessing import get_context
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from selfd.errors import SelfdError
from selfd.world.generate import SceneLook, SplitSpec, draw_look, frame_steps, setup_scene
from selfd.world.presets import get_preset

DONE = "videos.json"
TRUTH_SUFFIX = ".truth.npz"  # beside each video: the expert's trajectory, camera and conditions


@dataclass(frozen=True)
class WebSpec:
    hours: float = 1.0  # nominal hours of web video
    seconds_per_hour: float = 3600.0  # seconds of driving rendered per nominal hour
    video_fps: float = 10.0
    image_size: tuple[int, int] = (200, 112)
    seed: int = 0
    clip_seconds: float | None = None  # every clip this long; None: the preset's 20-30 s

    @property
    def split(self) -> SplitSpec:
        return SplitSpec("web", "train", 1, self.image_size, self.seed, self.clip_seconds)

    @property
    def record(self) -> dict:
        """The spec as videos.json keeps it (no clip_seconds when unset: older folders still match)."""
        spec = json.loads(json.dumps(asdict(self)))
        return {k: v for k, v in spec.items() if k != "clip_seconds" or v is not None}

    @cached_property
    def looks(self) -> list[SceneLook]:
        """Every clip's draws, in order, until the driving reaches hours x seconds_per_hour."""
        if not (self.hours > 0 and self.seconds_per_hour > 0 and self.video_fps > 0
                and (self.clip_seconds is None or self.clip_seconds > 0)):
            raise SelfdError(f"web video: hours, seconds_per_hour, video_fps and clip_seconds must be > 0: {self}")
        looks, total = [], 0.0
        while total < self.hours * self.seconds_per_hour - 1e-6:
            looks.append(draw_look(self.split, len(looks)))
            total += looks[-1].seconds
        return looks

    @property
    def scenes(self) -> int:
        return len(self.looks)


def web_statistics(spec: WebSpec, fps: float | None = None) -> dict[str, float]:
    """What the drawn web set holds (no rendering): clips, driving seconds, frames the video
    adapter keeps at `fps` (default: the preset's 2 Hz, as prepare reads them), the share of clips at
    night / dusk / in rain / cloudy / with left-hand traffic, and the camera rigs' spread."""
    looks, hz = spec.looks, fps or get_preset("web").sample_hz
    cams = [look.camera for look in looks]
    share = lambda test: float(np.mean([test(look) for look in looks]))  # noqa: E731
    video_s = [len(frame_steps(get_preset("web"), spec.video_fps, look.seconds)) / spec.video_fps
               for look in looks]  # a clip's video time; the adapter keeps a frame each 1/hz of it
    stats = {"clips": len(looks), "seconds": float(sum(video_s)),
             "frames": int(sum(len(np.arange(0, s - 1e-9, 1 / hz)) for s in video_s))}
    for time in ("day", "dusk", "night"):
        stats[time] = share(lambda look: look.appearance.time_of_day == time)
    for weather in ("clear", "cloudy", "rain"):
        stats[weather] = share(lambda look: look.appearance.weather == weather)
    stats["left_hand"] = share(lambda look: look.handedness == "left")
    for name in ("fov_deg", "mount_height", "pitch_deg"):
        values = np.array([getattr(c, name) for c in cams])
        stats |= {f"{name}_min": float(values.min()), f"{name}_max": float(values.max()),
                  f"{name}_std": float(values.std())}
    return stats


def _write_scene(args: tuple[WebSpec, int, str]) -> str:
    spec, scene, folder = args
    view = setup_scene(spec.split, scene)
    steps = frame_steps(get_preset("web"), spec.video_fps, view.look.seconds)
    name = f"web_{scene:05d}"
    writer = cv2.VideoWriter(str(Path(folder) / f"{name}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"),
                             spec.video_fps, spec.image_size)
    if not writer.isOpened():
        raise SelfdError(f"{folder}/{name}.mp4: OpenCV cannot write mp4 (no mp4v encoder)")
    for step in steps:
        writer.write(cv2.cvtColor(view.frame(step), cv2.COLOR_RGB2BGR))
    writer.release()
    cam, app, ep = view.camera, view.appearance, view.episode
    np.savez(Path(folder) / f"{name}{TRUTH_SUFFIX}", t=ep.t[steps] - ep.t[steps[0]], ego=ep.ego[steps],
             command=ep.command[steps], fov_deg=cam.fov_deg, mount_height=cam.mount_height,
             pitch_deg=cam.pitch_deg, time_of_day=app.time_of_day, weather=app.weather,
             handedness=view.town.handedness)
    return name


def write_web_videos(folder: str | Path, spec: WebSpec, workers: int = 1) -> Path:
    """Render the web videos into `folder` (atomically); a complete folder is reused as is."""
    folder = Path(folder)
    if (folder / DONE).exists():
        if json.loads((folder / DONE).read_text()).get("spec") == spec.record:
            return folder
        raise SelfdError(f"{folder}: holds web videos of another spec; choose another folder")
    tmp = folder.with_name(f"{folder.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}")
    try:
        tmp.mkdir(parents=True)
        jobs = [(spec, s, str(tmp)) for s in range(spec.scenes)]
        with get_context("fork").Pool(max(1, workers)) as pool:
            names = list(tqdm(pool.imap(_write_scene, jobs), total=len(jobs), desc="web videos",
                              unit="video", disable=None))
            pool.close()  # workers exit on their own (see selfd/world/generate.py iter_samples)
            pool.join()
        (tmp / DONE).write_text(json.dumps({"spec": spec.record, "videos": names}, indent=1))
        tmp.rename(folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder
