"""Pseudo-labelling: what-if cost of S = 10 queries vs one, labelling and VO throughput.

The teacher is a laptop-sized planner (bev_multi, resnet18, 200 x 112) and, for the cost
ratio, also the paper's (resnet34, 400 x 225); random weights (speed does not depend on them).
Frames come from a raw store, as in the label stage. The heads run per query include LBC's
three deconvolutions, which take the speed as input, so they cannot be shared across queries:
the honest limit of S queries' cost over one is (b + S d) / (b + d), b the backbone's and d the
heads' seconds, measured here in the same run (interleaved, medians).
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from benchmarks.harness import Result, rate
from benchmarks.limits import interleaved
from selfd.data.schema import Sample
from selfd.data.store import Store, StoreWriter
from selfd.labelers.label import teacher_labels
from selfd.labelers.sampling import uniform_queries
from selfd.models import PlannerConfig, build_planner
from selfd.vo.config import VOConfig
from selfd.vo.odometry import video_odometry
from selfd.world.webvideo import WebSpec, write_web_videos

SIZE = (200, 112)
PAPER_SIZE = (400, 225)
FRAMES = 32
BATCH = 16
S = 10
ROUNDS = 3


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


def _heads_limit(teacher, frames: Store) -> tuple[float, float]:
    """(b, d): seconds of the backbone and of the heads (decoder, projection, quality) on every
    frame in batches of BATCH, one query each, under inference_mode as the labeller runs."""
    images = torch.from_numpy(frames.images(range(len(frames)))).permute(0, 3, 1, 2)
    speed, command = torch.full((BATCH,), 5.0), torch.ones(BATCH, dtype=torch.int64)
    with torch.inference_mode():
        feats = [teacher.encode(images[a:a + BATCH]) for a in range(0, len(frames), BATCH)]

    def backbone() -> None:
        with torch.inference_mode():
            for a in range(0, len(frames), BATCH):
                teacher.encode(images[a:a + BATCH])

    def heads() -> None:
        with torch.inference_mode():
            for f in feats:
                teacher.decode(f, speed[:len(f)], command[:len(f)])
    t = interleaved({"b": backbone, "d": heads}, ROUNDS)
    return t["b"], t["d"]


def _whatif_cost(teacher, frames: Store) -> tuple[float, float, float]:
    """(S-query seconds / one-query seconds, its limit (b + S d) / (b + d), S-query frames/s)."""
    b, d = _heads_limit(teacher, frames)
    t = interleaved({"one": _labeller(teacher, frames, 1), "many": _labeller(teacher, frames, S)}, ROUNDS)
    return t["many"] / t["one"], (b + S * d) / (b + d), len(frames) / t["many"]


def run() -> list[Result]:
    torch.manual_seed(0)
    teacher = build_planner(PlannerConfig(backbone="resnet18", image_size=SIZE)).eval()
    paper = build_planner(PlannerConfig(backbone="resnet34", image_size=PAPER_SIZE)).eval()
    with tempfile.TemporaryDirectory() as tmp:
        frames, paper_frames = _frames(Path(tmp)), _frames(Path(tmp), PAPER_SIZE)
        cost, limit, many = _whatif_cost(teacher, frames)
        one = rate(_labeller(teacher, frames, 1), min_seconds=1.0)
        naive = rate(_full_forwards(teacher, frames, S), min_seconds=1.0)
        paper_cost, paper_limit, _ = _whatif_cost(paper, paper_frames)
        vo = _vo_rate(Path(tmp))
    note = f"bev_multi resnet18 {SIZE[0]}x{SIZE[1]}, batch {BATCH}, {torch.get_num_threads()} threads"
    paper_note = f"bev_multi resnet34 {PAPER_SIZE[0]}x{PAPER_SIZE[1]}, batch {BATCH}"
    return [Result("what-if S=10 cost / one query", cost, "x", "", f"limit (b + S d)/(b + d) = {limit:.2f}; {note}"),
            Result("what-if S=10 cost / its limit", cost / limit, "x", "<= 1.1", note),
            Result("what-if S=10 cost / one query, paper scale", paper_cost, "x", "",
                   f"limit {paper_limit:.2f}; {paper_note}"),
            Result("what-if S=10 cost / its limit, paper scale", paper_cost / paper_limit, "x", "<= 1.1", paper_note),
            Result("label throughput, S=10", many, "frames/s", "", note),
            Result("label throughput, S=1 (no_whatif)", one, "frames/s", "", note),
            Result("shared backbone speed-up over S=10 full passes", many / naive, "x", "", note),
            Result("VO throughput", vo, "video s/s", "", "200x112 10 fps web video, default VOConfig")]
