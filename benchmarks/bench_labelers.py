"""Pseudo-labelling: what-if cost of S = 10 queries vs one, labelling and VO throughput.

The teacher is a laptop-sized planner (bev_multi, resnet18, 200 x 112) and, for the cost
ratio, also the paper's (resnet34, 400 x 225); random weights (speed does not depend on them).
Frames come from a raw store, as in the label stage. The heads run per query include LBC's
three deconvolutions, which take the speed as input, so they cannot be shared across queries.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from benchmarks.harness import Result, rate
from selfd.data.schema import Sample
from selfd.data.store import Store, StoreWriter
from selfd.labelers import teacher_labels, uniform_queries
from selfd.models import PlannerConfig, build_planner
from selfd.vo import VOConfig, video_odometry
from selfd.world.webvideo import WebSpec, write_web_videos

SIZE = (200, 112)
PAPER_SIZE = (400, 225)
FRAMES = 32
BATCH = 16
S = 10


def _frames(root: Path, size: tuple[int, int] = SIZE) -> Store:
    rng = np.random.default_rng(0)
    path = root / f"frames-{size[0]}x{size[1]}"
    with StoreWriter(path, source="bench", config={}, image_size=size) as w:
        for i in range(FRAMES):
            meta = dict(dataset="web", split="web", scene="v.mp4", frame=i, timestamp=0.5 * i, city="u",
                        time_of_day="day", weather="clear", labelled=False)
            w.add(Sample(rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8), 0.0, 1, None, meta))
    return Store(path)


def _labeller(teacher, frames: Store, queries: int):
    rows = np.arange(len(frames))
    speeds, commands = uniform_queries(len(rows), queries, 12.0, np.random.default_rng(0))
    return lambda: teacher_labels(teacher, frames, rows, speeds, commands, BATCH)[0].shape[0]


def _full_forwards(teacher, frames: Store, queries: int):
    """The naive what-if: one whole forward pass (backbone included) per query."""
    images = torch.from_numpy(frames.images(range(len(frames)))).permute(0, 3, 1, 2)
    speeds = torch.rand(len(frames), queries) * 12.0
    commands = torch.randint(0, 3, (len(frames), queries))

    def run() -> int:
        with torch.inference_mode():
            for a in range(0, len(frames), BATCH):
                for q in range(queries):
                    teacher(images[a:a + BATCH], speeds[a:a + BATCH, q], commands[a:a + BATCH, q])
        return len(frames)
    return run


def _vo_rate(root: Path) -> float:
    """Seconds of 200 x 112, 10 fps web video per second of VO."""
    folder = write_web_videos(root / "web", WebSpec(hours=1.0, seconds_per_hour=60.0, image_size=SIZE))
    start = time.perf_counter()
    odo = video_odometry(folder / "web_00000.mp4", VOConfig(), until_s=30.0)
    return float(odo.track.t[-1]) / (time.perf_counter() - start)


def run() -> list[Result]:
    torch.manual_seed(0)
    teacher = build_planner(PlannerConfig(backbone="resnet18", image_size=SIZE)).eval()
    paper = build_planner(PlannerConfig(backbone="resnet34", image_size=PAPER_SIZE)).eval()
    with tempfile.TemporaryDirectory() as tmp:
        frames, paper_frames = _frames(Path(tmp)), _frames(Path(tmp), PAPER_SIZE)
        one = rate(_labeller(teacher, frames, 1))
        many = rate(_labeller(teacher, frames, S))
        naive = rate(_full_forwards(teacher, frames, S))
        paper_ratio = rate(_labeller(paper, paper_frames, 1)) / rate(_labeller(paper, paper_frames, S))
        vo = _vo_rate(Path(tmp))
    note = f"bev_multi resnet18 {SIZE[0]}x{SIZE[1]}, batch {BATCH}, {torch.get_num_threads()} threads"
    paper_note = f"bev_multi resnet34 {PAPER_SIZE[0]}x{PAPER_SIZE[1]}, batch {BATCH}"
    return [Result("what-if S=10 cost / one query", one / many, "x", "<= 1.5", note),
            Result("what-if S=10 cost / one query, paper scale", paper_ratio, "x", "<= 1.5", paper_note),
            Result("label throughput, S=10", many, "frames/s", "", note),
            Result("label throughput, S=1 (no_whatif)", one, "frames/s", "", note),
            Result("shared backbone speed-up over S=10 full passes", many / naive, "x", "", note),
            Result("VO throughput", vo, "video s/s", "", "200x112 10 fps web video, default VOConfig")]
