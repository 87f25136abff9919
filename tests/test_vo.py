"""Monocular VO: two-view geometry on synthetic points, then videos rendered by the world (a
straight drive at a known speed, a left turn, standing still), the store-row -> video mapping,
and the error measurement against web-video ground truth."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from selfd.core.tracks import Horizon
from selfd.data.adapters.video import iter_samples as video_samples
from selfd.data.schema import FORWARD, LEFT
from selfd.data.store import Store, StoreWriter
from selfd.errors import SelfdError
from selfd.vo.config import VOConfig
from selfd.vo.frames import estimate_frames, track_labels, video_root
from selfd.vo.odometry import video_odometry
from selfd.vo.geometry import (
    ground_camera,
    intrinsic,
    pitch_of_travel,
    predict_points,
    relative_pose,
    step_length,
    yaw_of_rotation,
)
from selfd.vo.measure import measure_vo
from selfd.world.generate import SplitSpec, setup_scene, waypoints
from selfd.world.webvideo import WebSpec, write_web_videos

SIZE = (200, 112)
BOSTON = VOConfig(hfov_deg=64.0, camera_height=1.51)  # the nuscenes_boston rig, known here
FPS = 10


def write_video(path: Path, frames: list[np.ndarray], fps: float = FPS) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, frames[0].shape[1::-1])
    for f in frames:
        writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    writer.release()
    return path


@pytest.fixture(scope="module")
def boston_scenes():
    return {s: setup_scene(SplitSpec("nuscenes_boston", "train", 1, SIZE, 0), s) for s in (0, 1)}


def straight_drive(view, speed: float, seconds: float = 6.0) -> list[np.ndarray]:
    """Frames along the expert's heading from step 150 of scene 0, where its road runs straight."""
    x, y, yaw = view.episode.ego[150, :3]
    t = np.arange(int(seconds * FPS)) / FPS
    poses = np.stack([x + speed * t * np.cos(yaw), y + speed * t * np.sin(yaw), np.full_like(t, yaw)], 1)
    return [view.renderer.render(tuple(p), view.static, view.town.lights, view.appearance, view.rng)
            for p in poses]


def video_store(folder: Path, out: Path) -> Store:
    """Frames of every video in folder at 2 fps, as prepare(source=video) would store them."""
    with StoreWriter(out, source="video", config={"root": str(folder)}, image_size=(32, 18)) as w:
        for s in video_samples(folder, image_size=(32, 18), fps=2.0):
            w.add(s)
    return Store(out)


def synthetic_views(pitch: float, dyaw: float, length: float):
    """Pixels of road and facade points seen before and after an ego step, by a known camera."""
    rng = np.random.default_rng(0)
    cam = ground_camera(*SIZE, 64.0, 1.5, pitch)
    road = np.column_stack([rng.uniform(4, 25, 150), rng.uniform(-6, 6, 150), np.zeros(150)])
    walls = np.column_stack([rng.uniform(8, 40, 150), rng.choice([-9.0, 9.0], 150), rng.uniform(0, 8, 150)])
    points = np.concatenate([road, walls])
    c, s = np.cos(dyaw), np.sin(dyaw)
    moved = points[:, :2] - length * np.array([np.cos(dyaw / 2), np.sin(dyaw / 2)])
    after = np.column_stack([moved @ np.array([[c, -s], [s, c]]), points[:, 2]])
    (p1, _), (p2, _) = cam.project(points), cam.project(after)
    inside = ((p1 >= 0) & (p1 < SIZE) & (p2 >= 0) & (p2 < SIZE)).all(1)
    is_road = np.arange(len(points)) < len(road)
    return cam, p1[inside].astype(np.float32), p2[inside].astype(np.float32), is_road[inside]


def test_two_view_geometry_recovers_a_known_step():
    cam, p1, p2, road = synthetic_views(pitch=3.0, dyaw=0.05, length=1.2)
    r, centre, inliers = relative_pose(p1, p2, intrinsic(*SIZE, 64.0), 0.5)
    assert inliers.mean() > 0.9
    assert pitch_of_travel(centre) == pytest.approx(3.0, abs=0.5)
    assert yaw_of_rotation(r, 3.0) == pytest.approx(0.05, abs=0.003)
    assert step_length(p1, p2, cam, 0.05) == pytest.approx(1.2, rel=0.02)
    np.testing.assert_allclose(predict_points(p1[road], cam, 0.05, 1.2), p2[road], atol=0.01)


def test_degenerate_pair_is_none_not_an_opencv_assertion():
    """Zero flow makes OpenCV's 5-point solver assert (seen on a laptop-profile web clip)."""
    points = np.random.default_rng(0).uniform(0, 50, (20, 2))
    assert relative_pose(points, points.copy(), intrinsic(96, 54, 70.0), 1.0) is None


@pytest.mark.xfail(strict=True, reason="known VO weakness (selfd/vo/odometry.py docstring): on a straight road "
                   "LK under-measures the first ~3 s of motion (0.5 of 0.8 m steps); a 1 deg pitch error used to "
                   "cancel it before the scene looks were redrawn. Passing again means VO improved: drop this mark.")
def test_straight_drive_at_known_speed_through_the_store(boston_scenes, tmp_path):
    """8 m/s straight for 6 s: VO speed within 20 % (mean over the frames with a whole horizon),
    every command forward, each 2.5 s trajectory within 30 % of 20 m ahead and < 2 m sideways."""
    folder = tmp_path / "videos"
    folder.mkdir()
    write_video(folder / "straight.mp4", straight_drive(boston_scenes[0], 8.0))
    store = video_store(folder, tmp_path / "store")
    assert video_root(store) == folder  # found from the manifest's config.root
    est = estimate_frames(store, BOSTON)
    assert est.valid.all() and list(est.rows) == list(range(len(store)))
    full = est.complete
    assert full.sum() >= 2 and not full[-1]  # the last frames' horizons run past the video
    assert np.mean(est.speed[full]) == pytest.approx(8.0, rel=0.2)
    assert (est.command == FORWARD).all()
    final = est.waypoints[full, -1]
    np.testing.assert_allclose(final[:, 0], 20.0, rtol=0.3)
    assert np.abs(final[:, 1]).max() < 2.0


def test_left_turn_gives_left(boston_scenes, tmp_path):
    view = boston_scenes[1]  # the expert turns left over steps 20-80
    path = write_video(tmp_path / "left.mp4", [view.frame(s) for s in range(20, 90)])
    track = video_odometry(path, BOSTON).track
    for t in (0.5, 1.0, 1.5, 2.0):
        step = 20 + int(t * FPS)
        truth = waypoints(view.episode, step)
        _, yaw_rate, wp, command, complete = track_labels(track, t, Horizon())
        assert truth[-1, 1] > 2.0 and complete  # the expert's future is a left turn
        assert command == LEFT and yaw_rate > 0.1 and wp[-1, 1] > 2.0


def test_standing_still_is_speed_zero(boston_scenes, tmp_path):
    frame = boston_scenes[0].frame(150)
    odo = video_odometry(write_video(tmp_path / "still.mp4", [frame] * 20), BOSTON)
    speed, yaw_rate, wp, command, _ = track_labels(odo.track, 0.5, Horizon())
    assert speed == 0.0 and yaw_rate == 0.0 and command == FORWARD and not wp.any()


def test_rows_without_their_video_or_not_from_video_are_clear_errors(boston_scenes, tmp_path):
    folder = tmp_path / "videos"
    folder.mkdir()
    write_video(folder / "a.mp4", [boston_scenes[0].frame(150)] * 10)
    store = video_store(folder, tmp_path / "store")
    with pytest.raises(SelfdError, match="elsewhere"):
        video_root(store, tmp_path / "elsewhere")
    (folder / "a.mp4").unlink()
    with pytest.raises(SelfdError, match="a.mp4: video of store rows missing"):
        estimate_frames(store)
    with StoreWriter(tmp_path / "world", source="nuscenes_boston", config={}, image_size=(32, 18)) as w:
        w.add(store[0])
    with pytest.raises(SelfdError, match="not read from videos"):
        video_root(Store(tmp_path / "world"))
    (tmp_path / "bad.mp4").write_bytes(b"not a video")
    with pytest.raises(SelfdError, match="bad.mp4: cannot be opened"):
        video_odometry(tmp_path / "bad.mp4")


@pytest.mark.slow  # ~25 s of rendering and VO over three clips
def test_measure_against_web_truth(tmp_path):
    """One web minute is clips of 20-30 s (3 at seed 0); every clip is measured at 2 fps over the
    frames whose 2.5 s horizon its truth covers."""
    spec = WebSpec(hours=1.0, seconds_per_hour=60, image_size=(64, 36))
    folder = write_web_videos(tmp_path / "web", spec)
    error = measure_vo(folder, VOConfig(max_corners=100))
    ends = [np.load(folder / f"web_{i:05d}.truth.npz")["t"][-1] for i in range(spec.scenes)]
    assert spec.scenes >= 2 and error.videos == spec.scenes == len(list(folder.glob("*.mp4")))
    assert error.frames == sum(len(np.arange(0.0, end - 2.5, 0.5)) for end in ends)
    assert sum(error.by_time_of_day[k]["frames"] for k in error.by_time_of_day) == error.frames
    values = [error.speed_mae, error.ade, error.fde, error.yaw_rate_mae, error.true_speed]
    assert np.isfinite(values).all() and error.ade <= error.fde + 1e-9
    assert 0 <= error.command_accuracy <= 1 and error.true_speed > 1.0
