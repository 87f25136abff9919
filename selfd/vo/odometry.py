"""Monocular visual odometry of one driving video: corners tracked by pyramidal Lucas-Kanade
between frames `step_s` apart; the essential matrix + pose recovery (OpenCV) give each step's
yaw and the direction of travel (hence the camera pitch, per chunk of video); road features
mapped onto the ground through the assumed height and that pitch give the metric step length;
the steps integrate into an ego pose track (`selfd.core.tracks.PoseTrack`).

A web video's camera is unknown, so the intrinsic (HFOV) and the height are assumptions; the
errors they cause are measured on the web preset by `selfd.vo.measure` (see its docstring).
Known weaknesses, seen there: at night the lit road is the headlight pool, whose only texture
is sensor noise, so the metric steps collapse and speed is underestimated; LK starts from the
previous step's prediction and tends to stay near it on weak texture, so the first ~3 s of
a video (steps ~0.5 of the true 0.8 m at 8 m/s, rising to ~0.75) and sudden speed changes are
underestimated; a wrong assumed height scales every distance by the same factor, and a pitch
error of 1 deg scales near road distances by ~20 % (the chunk pitch varies that much between
renderings of one drive). Cars do not slide: the travel direction is the heading turned by
half the step's yaw, which ignores the camera's (unknown) offset from the rear axle.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from selfd.core.tracks import PoseTrack
from selfd.errors import SelfdError
from selfd.vo.config import VOConfig
from selfd.vo.geometry import (
    compose,
    ground_camera,
    intrinsic,
    pitch_of_travel,
    predict_points,
    relative_pose,
    step_length,
    yaw_of_rotation,
)

FB_MAX_PX = 1.0  # forward-backward LK disagreement above this drops a track
REFINE_M = 0.1  # metres: a step this far from LK's guess is measured again from its own value
REFINE_TRIES = 4
MAX_PITCH_DEG = 25.0  # directions of travel steeper than this are not driving along the road
LK = {"winSize": (21, 21), "maxLevel": 3}


@dataclass
class VideoOdometry:
    """A video's VO result: the pose track and how much of it the geometry supported."""

    path: Path
    track: PoseTrack | None  # None: fewer than two frames, or no metric step anywhere
    pairs: int
    pairs_ok: float  # share of moving pairs with a usable essential matrix
    pairs_scaled: float  # share of moving pairs with a metric step from road features
    pitch_deg: float  # median estimated camera pitch


def _corners(grey: np.ndarray, cfg: VOConfig) -> np.ndarray:
    """Corners of the top and bottom halves separately, so the weakly textured road gets its share."""
    h, w = grey.shape
    parts = []
    for top, bottom in ((0, h // 2), (h // 2, h)):
        mask = np.zeros_like(grey)
        mask[top:bottom] = 255
        found = cv2.goodFeaturesToTrack(grey, cfg.max_corners, 0.005, max(3, w // 80), mask=mask)
        if found is not None:
            parts.append(found.reshape(-1, 2))
    return np.concatenate(parts).astype(np.float32) if parts else np.zeros((0, 2), np.float32)


def track_features(g1: np.ndarray, g2: np.ndarray, cfg: VOConfig,
                   guess=None) -> tuple[np.ndarray, np.ndarray]:
    """Corners of g1 and where they are in g2, forward-backward checked. guess(p1) -> expected
    positions in g2 starts the search there (fast motion would outrun LK's pyramid otherwise)."""
    p1 = _corners(g1, cfg)
    if len(p1) == 0:
        return p1, p1
    start = None if guess is None else guess(p1)
    flags = 0 if start is None else cv2.OPTFLOW_USE_INITIAL_FLOW
    p2, ok, _ = cv2.calcOpticalFlowPyrLK(g1, g2, p1, start, flags=flags, **LK)
    back_start = None if start is None else p2 - (start - p1)  # the same guess, reversed
    back, ok_back, _ = cv2.calcOpticalFlowPyrLK(g2, g1, p2, back_start, flags=flags, **LK)
    keep = (ok.ravel() == 1) & (ok_back.ravel() == 1) & (np.linalg.norm(back - p1, axis=1) < FB_MAX_PX)
    return p1[keep], p2[keep]


def grey_frames(path: Path, cfg: VOConfig, until_s: float | None):
    """(time s, grey frame) every step_s of video time up to until_s, at most max_width wide."""
    capture = cv2.VideoCapture(str(path))
    rate = capture.get(cv2.CAP_PROP_FPS) if capture.isOpened() else 0.0
    if not capture.isOpened() or not rate or not np.isfinite(rate) or rate <= 0:
        capture.release()
        raise SelfdError(f"{path}: cannot be opened as a video with a frame rate")
    stride, index = max(1, round(cfg.step_s * rate)), 0
    try:
        while (until_s is None or index / rate <= until_s + stride / rate) and capture.grab():
            if index % stride == 0:
                ok, frame = capture.retrieve()
                if not ok or frame is None:
                    break
                grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
                if grey.shape[1] > cfg.max_width:
                    size = (cfg.max_width, round(grey.shape[0] * cfg.max_width / grey.shape[1]))
                    grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
                yield index / rate, grey
            index += 1
    finally:
        capture.release()


@dataclass
class _Pair:
    """What one frame pair measured: tracks, whether it moved, and its essential-matrix pose."""

    p1: np.ndarray
    p2: np.ndarray
    moving: bool
    pose: tuple | None  # (R, C, inliers) of relative_pose


def _measure(g1: np.ndarray, g2: np.ndarray, cfg: VOConfig, guess) -> _Pair:
    h, w = g1.shape
    px = w / 200.0  # thresholds are given at 200 px width
    p1, p2 = track_features(g1, g2, cfg, guess)
    flow = np.linalg.norm(p2 - p1, axis=1)
    moving = len(p1) > 0 and np.percentile(flow, 75) >= cfg.min_flow_px * px
    if not moving:
        return _Pair(p1, p2, False, None)
    # Image-fixed patterns (headlight beams, logos, the bonnet) track as zero flow, and zero flow
    # fits any forward translation's epipolar geometry: drop them before pose and scale.
    p1, p2 = p1[flow >= cfg.min_flow_px * px], p2[flow >= cfg.min_flow_px * px]
    return _Pair(p1, p2, True, relative_pose(p1, p2, intrinsic(w, h, cfg.hfov_deg), cfg.ransac_px * px))


def _measure_refined(g1: np.ndarray, g2: np.ndarray, cfg: VOConfig, camera, last) -> tuple[_Pair, np.ndarray]:
    """Measure a pair with the previous step as LK's guess; measure it again from its own step
    when that differs much (starting off, braking hard), since LK misses what it is not near."""
    step = np.asarray(last)
    for _ in range(REFINE_TRIES):
        guess = (lambda p, s=step: predict_points(p, camera, s[0], s[1])) if step[2] else None
        pair = _measure(g1, g2, cfg, guess)
        new = np.nan_to_num(_step(pair, camera))
        if abs(new[1] - step[1]) <= REFINE_M + 0.1 * new[1]:
            break
        step = new
    return pair, new


def _step(pair: _Pair, camera) -> tuple[float, float, float, float]:
    """(dyaw, metric length, moving, geometry ok); NaN where unknown."""
    if not pair.moving:
        return 0.0, 0.0, 0.0, 1.0
    if pair.pose is None:
        return np.nan, step_length(pair.p1, pair.p2, camera, 0.0), 1.0, 0.0
    r, _, inliers = pair.pose
    dyaw = yaw_of_rotation(r, camera.pitch_deg)
    return dyaw, step_length(pair.p1[inliers], pair.p2[inliers], camera, dyaw), 1.0, 1.0


def _pitch_of(pair: _Pair) -> float | None:
    """The camera pitch implied by a pair's direction of travel (None when implausible)."""
    if pair.pose is None:
        return None
    pitch = pitch_of_travel(pair.pose[1])
    return pitch if abs(pitch) < MAX_PITCH_DEG else None


def _fill(values: np.ndarray) -> np.ndarray:
    """NaNs replaced by linear interpolation over the pair index (ends held); all-NaN stays."""
    good = np.isfinite(values)
    if good.all() or not good.any():
        return values
    i = np.arange(len(values))
    return np.interp(i, i[good], values[good])


def _running_median(values: np.ndarray, times: np.ndarray, window: float) -> np.ndarray:
    """Median of the finite values within +-window/2 of each time (NaN where there are none)."""
    lo = np.searchsorted(times, times - window / 2, "left")
    hi = np.searchsorted(times, times + window / 2, "right")
    out = np.full(len(values), np.nan)
    for i, (a, b) in enumerate(zip(lo, hi)):
        near = values[a:b][np.isfinite(values[a:b])]
        if len(near):
            out[i] = np.median(near)
    return out


def _pair_steps(path: Path, cfg: VOConfig, until_s: float | None):
    """Frame times, per-pair (dyaw, length, moving, ok) and the chunk pitches of a video.

    Each chunk's steps use its median pitch; while a chunk is read, its pitch so far (else the
    last chunk's) and the previous step predict where features go."""
    times, rows, pitches, chunk, seen, prev, start = [], [], [cfg.pitch_deg], [], [], None, 0.0
    last = (0.0, 0.0, 0.0, 1.0)
    for t, grey in grey_frames(path, cfg, until_s):
        if prev is not None:
            pitch = float(np.median(seen)) if seen else pitches[-1]
            camera = ground_camera(grey.shape[1], grey.shape[0], cfg.hfov_deg, cfg.camera_height, pitch)
            pair, last = _measure_refined(prev, grey, cfg, camera, last)
            chunk.append(pair)
            seen += [p for p in [_pitch_of(pair)] if p is not None]
        if chunk and t - start >= cfg.chunk_s:
            rows += _chunk_rows(chunk, grey.shape, cfg, pitches, seen)
            chunk, seen, start = [], [], t
        times.append(t)
        prev = grey
    if chunk:
        rows += _chunk_rows(chunk, prev.shape, cfg, pitches, seen)
    return np.array(times), np.array(rows).reshape(-1, 4), pitches[1:]


def _chunk_rows(chunk: list[_Pair], shape: tuple[int, int], cfg: VOConfig, pitches: list[float],
                seen: list[float]) -> list[tuple]:
    """The chunk's steps at its median pitch (appended to `pitches`)."""
    pitches.append(float(np.median(seen)) if seen else pitches[-1])
    camera = ground_camera(shape[1], shape[0], cfg.hfov_deg, cfg.camera_height, pitches[-1])
    return [_step(pair, camera) for pair in chunk]


def video_odometry(path, cfg: VOConfig = VOConfig(), until_s: float | None = None) -> VideoOdometry:
    """VO over `path` from its start to `until_s` seconds (the end when None)."""
    cfg.check()
    path = Path(path)
    times, steps, pitches = _pair_steps(path, cfg, until_s)
    if len(steps) == 0:
        return VideoOdometry(path, None, 0, 0.0, 0.0, cfg.pitch_deg)
    dyaw, raw, moving, ok = steps.T
    moving = moving > 0
    mid = (times[:-1] + times[1:]) / 2
    lengths = np.clip(_fill(_running_median(raw, mid, cfg.smooth_s)), 0.0, None)
    share = (lambda a: float(a[moving].mean()) if moving.any() else 1.0)
    report = (len(steps), share(ok > 0), share(np.isfinite(raw)), float(np.median(pitches)))
    if moving.any() and not np.isfinite(lengths).any():
        return VideoOdometry(path, None, *report)
    dyaw = np.nan_to_num(_fill(dyaw))
    lengths = np.where(moving, np.nan_to_num(lengths), 0.0)
    poses = [np.zeros(3)]
    for a, s in zip(dyaw, lengths):
        poses.append(compose(poses[-1], (s * np.cos(a / 2), s * np.sin(a / 2), a)))
    poses = np.array(poses)
    return VideoOdometry(path, PoseTrack(times, poses[:, :2], poses[:, 2], source=str(path)), *report)
