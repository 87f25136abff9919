"""Embedded world: render rate per core, and preparing a 13K nS-Boston-like split."""
from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import replace

import cv2
from benchmarks.harness import Result, rate, wall
from selfd.data.prepare import PrepareArgs, prepare
from selfd.world.generate import SplitSpec, frame_steps, setup_scene
from selfd.world.presets import get_preset


def render_rate(time_of_day: str, weather: str) -> tuple[float, int]:
    """Frames/s of one core over a real town scene; also the number of boxes in the scene."""
    view = setup_scene(SplitSpec("nuscenes_boston", image_size=(200, 112)), 0)
    view.look = replace(view.look, appearance=replace(view.appearance, time_of_day=time_of_day, weather=weather))
    steps = frame_steps(get_preset("nuscenes_boston"), fps=10.0)
    counter = iter(range(10**9))

    def frames() -> int:
        for _ in range(20):
            view.frame(int(steps[next(counter) % len(steps)]))
        return 20

    return rate(frames), len(view.static) + view.episode.others.shape[1]


def run() -> list[Result]:
    cv2.setNumThreads(1)
    out = []
    for tod, weather in (("day", "clear"), ("night", "rain")):
        fps, boxes = render_rate(tod, weather)
        out.append(Result(f"render 200x112 {tod}/{weather}", fps, "frames/s/core", ">= 300",
                          f"nuscenes_boston town, {boxes} boxes in the scene"))
    tmp = tempfile.mkdtemp()
    try:
        args = PrepareArgs(source="nuscenes_boston", out=f"{tmp}/boston", scale=1.0, size=(200, 112),
                           workers=os.cpu_count() or 1)
        seconds = wall(lambda: prepare(args))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out.append(Result("prepare nuscenes_boston 13K samples 200x112", seconds, "s", "<= 120",
                      f"{os.cpu_count()} worker processes, {13000 / seconds:.0f} samples/s"))
    return out
