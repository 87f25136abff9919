"""Real-data adapters: preparing nuScenes-format 1600x900 JPEGs at 400x225, and video sampling."""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np

from benchmarks.harness import Result, wall
from selfd.data.adapters.video import VideoScan, iter_samples as video_samples
from selfd.data.prepare import PrepareArgs, prepare
from selfd.data.store import Store
from selfd.world.generate import SplitSpec, render_scene
from tests.fixtures_real import NuScene, write_nuscenes, write_video

SCENES, SECONDS = 12, 20.0  # 12 nuScenes-like scenes of 20 s: 41 key frames each


def camera_jpeg() -> bytes:
    """A world frame at nuScenes' CAM_FRONT size, with sensor-like noise, as a JPEG (q 90)."""
    frame = render_scene(SplitSpec("nuscenes_boston", image_size=(400, 225)), 0)[0].image
    big = cv2.resize(frame, (1600, 900), interpolation=cv2.INTER_CUBIC)
    big = np.clip(big + np.random.default_rng(0).normal(0, 6, big.shape), 0, 255).astype(np.uint8)
    return cv2.imencode(".jpg", cv2.cvtColor(big, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes()


def nuscenes_rate(tmp: Path) -> tuple[float, int, int]:
    root = write_nuscenes(tmp / "nuscenes", [NuScene(f"scene-{i:04d}", duration=SECONDS) for i in range(SCENES)])
    data = camera_jpeg()
    for path in (root / "samples").rglob("*.jpg"):
        path.write_bytes(data)
    args = PrepareArgs(source="nuscenes", root=str(root), split="nuscenes_boston", size=(400, 225),
                       out=str(tmp / "store"))
    seconds = wall(lambda: prepare(args))
    n = len(Store(tmp / "store"))
    return n / seconds, n, len(data)


def video_rate(tmp: Path) -> float:
    folder = tmp / "videos"
    folder.mkdir()
    for i in range(3):
        write_video(folder / f"drive_{i}.mp4", seconds=60.0, fps=30.0, size=(640, 360))
    scan = VideoScan()
    seconds = wall(lambda: sum(1 for _ in video_samples(folder, image_size=(200, 112), fps=2.0, scan=scan)))
    return scan.seconds / seconds


def run() -> list[Result]:
    tmp = Path(tempfile.mkdtemp())
    try:
        fps, n, size = nuscenes_rate(tmp)
        realtime = video_rate(tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return [Result("prepare nuScenes CAM_FRONT 1600x900 -> 400x225", fps, "frames/s", ">= 200",
                   f"{n} key frames, {size // 1000} KB JPEGs, decode threads = cores"),
            Result("video sampling at 2 fps (640x360, 30 fps mp4)", realtime, "x real time", ">= 20")]
