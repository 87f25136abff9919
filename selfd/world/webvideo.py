"""The `web` preset as real web video: mp4 files written with OpenCV's VideoWriter, read back
later by the same video adapter a user's own folder of driving videos goes through.

Beside each video a `<name>.truth.npz` keeps the expert's trajectory (for measuring visual
odometry, never for training). `seconds_per_hour` scales how much driving one nominal hour
stands for (3600 = real time; the laptop profile renders less and says so).
"""
from __future__ import annotations

import json
import os
import shutil
import uuid
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from selfd.errors import SelfdError
from selfd.world.generate import SplitSpec, frame_steps, setup_scene
from selfd.world.presets import get_preset

DONE = "videos.json"


@dataclass(frozen=True)
class WebSpec:
    hours: float = 1.0  # nominal hours of web video
    seconds_per_hour: float = 3600.0  # seconds of driving rendered per nominal hour
    video_fps: float = 10.0
    image_size: tuple[int, int] = (200, 112)
    seed: int = 0

    @property
    def scenes(self) -> int:
        if not (self.hours > 0 and self.seconds_per_hour > 0 and self.video_fps > 0):
            raise SelfdError(f"web video: hours, seconds_per_hour and video_fps must be > 0: {self}")
        return max(1, int(np.ceil(self.hours * self.seconds_per_hour / get_preset("web").scene_seconds)))


def _write_scene(args: tuple[WebSpec, int, str]) -> str:
    spec, scene, folder = args
    view = setup_scene(SplitSpec("web", "train", 1, spec.image_size, spec.seed), scene)
    steps = frame_steps(get_preset("web"), spec.video_fps)
    name = f"web_{scene:05d}"
    writer = cv2.VideoWriter(str(Path(folder) / f"{name}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"),
                             spec.video_fps, spec.image_size)
    if not writer.isOpened():
        raise SelfdError(f"{folder}/{name}.mp4: OpenCV cannot write mp4 (no mp4v encoder)")
    for step in steps:
        writer.write(cv2.cvtColor(view.frame(step), cv2.COLOR_RGB2BGR))
    writer.release()
    cam, app, ep = view.camera, view.appearance, view.episode
    np.savez(Path(folder) / f"{name}.truth.npz", t=ep.t[steps] - ep.t[steps[0]], ego=ep.ego[steps],
             command=ep.command[steps], fov_deg=cam.fov_deg, mount_height=cam.mount_height,
             pitch_deg=cam.pitch_deg, time_of_day=app.time_of_day, weather=app.weather,
             handedness=view.town.handedness)
    return name


def write_web_videos(folder: str | Path, spec: WebSpec, workers: int = 1) -> Path:
    """Render the web videos into `folder` (atomically); a complete folder is reused as is."""
    folder = Path(folder)
    if (folder / DONE).exists():
        if json.loads((folder / DONE).read_text()).get("spec") == json.loads(json.dumps(asdict(spec))):
            return folder
        raise SelfdError(f"{folder}: holds web videos of another spec; choose another folder")
    tmp = folder.with_name(f"{folder.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}")
    try:
        tmp.mkdir(parents=True)
        jobs = [(spec, s, str(tmp)) for s in range(spec.scenes)]
        with get_context("fork").Pool(max(1, workers)) as pool:
            names = list(tqdm(pool.imap(_write_scene, jobs), total=len(jobs), desc="web videos",
                              unit="video", disable=None))
        (tmp / DONE).write_text(json.dumps({"spec": asdict(spec), "videos": names}, indent=1))
        tmp.rename(folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder
