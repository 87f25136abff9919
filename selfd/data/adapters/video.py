"""Web-video reader: a folder of driving videos -> unlabelled samples at a set frame rate.

Files (mp4, mkv, avi, webm, any depth, sorted) are read with cv2.VideoCapture; a frame is
kept each 1/fps seconds of video time (frame index / the container's frame rate). No labels:
waypoints None, speed 0, command FORWARD, labelled False, dataset "web". `max_hours` stops
after that much video has been read in total. A file that cannot be opened or decodes no
frame is skipped with a warning and recorded in the `VideoScan` passed as `scan=`; a file
that stops decoding early keeps the frames it gave and is recorded as truncated. A folder
where no file is readable raises SelfdError.
"""
from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from selfd.data.adapters.common import bgr_to_sample_image, make_meta, require_dir, unlabelled_sample
from selfd.data.schema import Sample
from selfd.errors import SelfdError

SUFFIXES = (".mp4", ".mkv", ".avi", ".webm")
log = logging.getLogger(__name__)


@dataclass
class VideoScan:
    """What a pass over a video folder read and skipped."""

    files: int = 0  # video files found
    read: int = 0  # files that gave at least one frame
    frames: int = 0  # samples yielded
    seconds: float = 0.0  # video time read
    skipped: list[tuple[str, str]] = field(default_factory=list)  # (file, why)
    truncated: list[str] = field(default_factory=list)  # files that stopped decoding early


def find_videos(root) -> list[Path]:
    root = require_dir(root, "video folder")
    files = sorted(p for p in root.rglob("*") if p.suffix.lower() in SUFFIXES and p.is_file())
    if not files:
        raise SelfdError(f"{root}: no video files ({', '.join(SUFFIXES)})")
    return files


def _opened(path: Path) -> tuple[cv2.VideoCapture, float]:
    """An open capture and its frame rate; raises _Unreadable."""
    capture = cv2.VideoCapture(str(path))
    rate = capture.get(cv2.CAP_PROP_FPS) if capture.isOpened() else 0.0
    if not capture.isOpened():
        raise _Unreadable("cannot be opened (unknown container, or corrupt/truncated)")
    if not rate or not np.isfinite(rate) or rate <= 0:
        capture.release()
        raise _Unreadable("has no frame rate")
    return capture, rate


def _file_samples(path: Path, scene: str, split: str, image_size, fps: float, budget_s: float,
                  scan: VideoScan) -> Iterator[Sample]:
    """Samples of one file every 1/fps s of video time, up to budget_s seconds of it."""
    try:
        capture, rate = _opened(path)
    except _Unreadable as e:
        _skip(scan, path, str(e))
        return
    expected, index, kept, next_t = int(capture.get(cv2.CAP_PROP_FRAME_COUNT)), 0, 0, 0.0
    try:
        while index / rate < budget_s and capture.grab():
            t, index = index / rate, index + 1
            if t + 1e-9 < next_t:
                continue
            ok, frame = capture.retrieve()
            if not ok or frame is None:
                break
            meta = make_meta("web", split, scene, kept, t, "unknown", "unknown", "unknown", labelled=False)
            kept, scan.frames = kept + 1, scan.frames + 1
            yield unlabelled_sample(bgr_to_sample_image(frame, image_size), meta)
            while next_t <= t + 1e-9:
                next_t += 1.0 / fps
    finally:
        capture.release()
        scan.seconds += index / rate
    if kept == 0:
        _skip(scan, path, "decodes no frame")
        return
    scan.read += 1
    if index / rate < budget_s and index < expected - max(2, 0.02 * expected):
        log.warning("%s: stopped decoding after %d of %d frames (truncated?); kept %d samples",
                    path, index, expected, kept)
        scan.truncated.append(str(path))


def _skip(scan: VideoScan, path: Path, why: str) -> None:
    log.warning("%s: %s; skipped", path, why)
    scan.skipped.append((str(path), why))


class _Unreadable(Exception):
    pass


def iter_samples(root, *, split: str = "web", image_size: tuple[int, int], fps: float = 2.0,
                 max_hours: float | None = None, scan: VideoScan | None = None,
                 k=None, dt=None, command_threshold=None) -> Iterator[Sample]:
    """Unlabelled samples from every video under root; `scan` (optional) receives the tally.
    The label arguments (k, dt, command_threshold) are accepted for a uniform call and unused."""
    if fps <= 0:
        raise SelfdError(f"{root}: fps must be positive, got {fps}")
    files, scan = find_videos(root), scan if scan is not None else VideoScan()
    scan.files = len(files)
    budget = float("inf") if max_hours is None else max_hours * 3600.0
    for path in tqdm(files, desc="videos", unit="file", disable=None):
        if scan.seconds >= budget:
            break
        scene = path.relative_to(root).as_posix()
        yield from _file_samples(path, scene, split, image_size, fps, budget - scan.seconds, scan)
    if scan.read == 0:
        first = scan.skipped[0] if scan.skipped else ("", "no video time within max_hours")
        raise SelfdError(f"{root}: none of the {len(files)} video files is readable "
                         f"(e.g. {first[0]}: {first[1]})")
