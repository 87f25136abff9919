"""Real-data adapters on tiny fixtures written in each dataset's own format (fixtures_real)."""
from __future__ import annotations

import json
import math
import shutil

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.feather as feather
import pyarrow.parquet as pq
import pytest

from fixtures_real import (LEFT_TURN, NuScene, jpeg, truncate, write_argoverse1, write_argoverse2,
                           write_nuscenes, write_video, write_waymo)
from selfd.core.tracks import PoseTrack
from selfd.data.adapters import argoverse, get_adapter, nuscenes, video, waymo
from selfd.data.adapters.common import decode_jpeg, jpeg_size
from selfd.data.schema import FORWARD, LEFT, META_COLUMNS
from selfd.errors import SelfdError

SIZE = (80, 45)  # W, H
STRAIGHT_WAYPOINTS = [[2.5, 0], [5, 0], [7.5, 0], [10, 0], [12.5, 0]]


def check_straight(sample, dataset: str):
    assert sample.image.shape == (45, 80, 3) and sample.image.dtype == np.uint8
    np.testing.assert_allclose(sample.waypoints, STRAIGHT_WAYPOINTS, atol=1e-3)
    assert sample.waypoints.dtype == np.float32
    assert sample.speed == pytest.approx(5.0, abs=1e-3)
    assert sample.command == FORWARD
    assert tuple(sample.meta) == META_COLUMNS
    assert sample.meta["dataset"] == dataset and sample.meta["labelled"] is True


def check_parked_car(sample, x: float):
    """One vehicle (the pedestrian is not an agent), standing still x metres ahead."""
    assert sample.agents.shape == (5, 1, 5) and sample.agents.dtype == np.float32
    np.testing.assert_allclose(sample.agents[:, 0], [[x, 0, 0, 4.5, 1.9]] * 5, atol=1e-3)


# --- nuScenes -------------------------------------------------------------------------------

@pytest.fixture
def nus(tmp_path):
    return write_nuscenes(tmp_path, [
        NuScene("scene-0001", description="Straight past the train station, nightclub"),
        NuScene("scene-0002", drive=LEFT_TURN, description="Turn left at intersection"),
        NuScene("scene-0003", location="singapore-onenorth", description="Night, rain, peds"),
    ])


def test_nuscenes_straight_boston(nus):
    samples = list(nuscenes.iter_samples(nus, split="nuscenes_boston", image_size=SIZE))
    first = [s for s in samples if s.meta["scene"] == "scene-0001"]
    assert len(first) == 4  # key frames at 0..1.5 s have the full 2.5 s horizon within 4 s
    for s in first:
        check_straight(s, "nuscenes")
    meta = first[1].meta
    assert (meta["split"], meta["city"], meta["frame"]) == ("nuscenes_boston", "boston-seaport", 1)
    assert (meta["time_of_day"], meta["weather"]) == ("day", "clear")
    assert meta["timestamp"] == pytest.approx(1530000000.5)
    assert nuscenes.count(nus, split="nuscenes_boston") == len(samples) == 8


def test_nuscenes_left_turn_and_agents(nus):
    samples = list(nuscenes.iter_samples(nus, split="nuscenes_boston", image_size=SIZE))
    turn = [s for s in samples if s.meta["scene"] == "scene-0002"]
    assert all(s.command == LEFT for s in turn)
    assert turn[0].waypoints[-1, 1] == pytest.approx(20 * (1 - math.cos(0.625)), abs=0.01)
    straight = [s for s in samples if s.meta["scene"] == "scene-0001"]
    check_parked_car(straight[0], 10.0)
    check_parked_car(straight[1], 7.5)  # half a second later the ego is 2.5 m closer


def test_nuscenes_singapore_night_rain(nus):
    samples = list(nuscenes.iter_samples(nus, split="nuscenes_singapore", image_size=SIZE, k=3))
    assert {s.meta["scene"] for s in samples} == {"scene-0003"}
    assert len(samples) == 6 and samples[0].waypoints.shape == (3, 2)  # k=3: t <= 2.5 s
    assert {(s.meta["split"], s.meta["city"], s.meta["time_of_day"], s.meta["weather"]) for s in samples} == {
        ("nuscenes_singapore", "singapore-onenorth", "night", "rain")}


def _edit_table(root, name, edit):
    path = root / "v1.0-mini" / f"{name}.json"
    records = json.loads(path.read_text())
    edit(records)
    path.write_text(json.dumps(records))


def _first_key_image(root):
    return sorted((root / "samples" / "CAM_FRONT").glob("scene-0001*.jpg"))[0]


@pytest.mark.parametrize("fault, named", [
    (lambda r: (r / "v1.0-mini" / "ego_pose.json").unlink(), "ego_pose.json: missing"),
    (lambda r: _edit_table(r, "sample_data", lambda t: t[0].update(ego_pose_token="nope")), "sample_data.json"),
    (lambda r: _edit_table(r, "ego_pose", lambda t: t[3].update(translation=[float("nan"), 0, 0])), "ego_pose.json"),
    (lambda r: _edit_table(r, "sample_data", lambda t: [d.pop("filename") for d in t[:1]]), "sample_data.json"),
    (lambda r: _first_key_image(r).write_bytes(b"\xff\xd8garbage\xff\xd9"), ".jpg: corrupt JPEG"),
    (lambda r: truncate(_first_key_image(r)), ".jpg: truncated JPEG"),
])
def test_nuscenes_bad_input(nus, fault, named):
    fault(nus)
    with pytest.raises(SelfdError, match=named.replace(".", r"\.")):
        list(nuscenes.iter_samples(nus, split="nuscenes_boston", image_size=SIZE))


def test_nuscenes_wrong_root_and_split(tmp_path, nus):
    with pytest.raises(SelfdError, match="not a directory"):
        list(nuscenes.iter_samples(tmp_path / "nowhere", split="nuscenes_boston", image_size=SIZE))
    with pytest.raises(SelfdError, match="no v1.0-"):
        list(nuscenes.iter_samples(nus / "samples", split="nuscenes_boston", image_size=SIZE))
    with pytest.raises(SelfdError, match="unknown nuScenes split"):
        list(nuscenes.iter_samples(nus, split="boston", image_size=SIZE))


# --- Argoverse ------------------------------------------------------------------------------

def test_argoverse1_straight_turn_and_agents(tmp_path):
    write_argoverse1(tmp_path / "train1", "log-straight")
    write_argoverse1(tmp_path / "train1", "log-left", drive=LEFT_TURN, city="MIA")
    samples = list(argoverse.iter_samples(tmp_path, image_size=SIZE))
    by_log = {name: [s for s in samples if s.meta["scene"] == name] for name in ("log-straight", "log-left")}
    assert len(by_log["log-straight"]) == 3 == argoverse.count(tmp_path) / 2  # frames 0.5 s apart
    for s in by_log["log-straight"]:
        check_straight(s, "argoverse")
        assert (s.meta["city"], s.meta["time_of_day"], s.meta["weather"]) == ("PIT", "unknown", "unknown")
    t0 = 0.005 + 1 / 30  # first camera frame after the first sweep
    check_parked_car(by_log["log-straight"][0], 10 - 5 * t0)
    assert all(s.command == LEFT and s.meta["city"] == "MIA" for s in by_log["log-left"])


def test_argoverse2_with_conditions(tmp_path):
    write_argoverse2(tmp_path / "sensor" / "train", "log-av2")
    csv = tmp_path / "conditions.csv"
    csv.write_text("log_id,time_of_day,weather\nlog-av2,night,rain\n")
    samples = list(argoverse.iter_samples(tmp_path, image_size=SIZE, conditions=csv))
    assert len(samples) == 3
    for s in samples:
        check_straight(s, "argoverse")
        assert (s.meta["city"], s.meta["time_of_day"], s.meta["weather"]) == ("MIA", "night", "rain")
    check_parked_car(samples[0], 10 - 5 * 0.02)


def _nan_av2_pose(log):
    table = feather.read_table(log / "city_SE3_egovehicle.feather").to_pylist()
    table[5]["tx_m"] = float("nan")
    feather.write_feather(pa.Table.from_pylist(table), log / "city_SE3_egovehicle.feather")


@pytest.mark.parametrize("fault, named", [
    (lambda log: next((log / "poses").glob("*.json")).write_text('{"rotation": [1, 0, 0, NaN], '
                                                               '"translation": [0, 0, 0]}'),
     r"city_SE3_egovehicle_\d+\.json: NaN"),
    (lambda log: (log / "city_info.json").unlink(), "city_info.json: missing"),
    (lambda log: next((log / "poses").glob("*.json")).write_text("{"), "not valid JSON"),
    (lambda log: sorted((log / "ring_front_center").glob("*.jpg"))[0].write_bytes(b"junk"), "not a JPEG"),
    (lambda log: shutil.rmtree(log / "poses"), r"log-1: Argoverse log without poses"),  # never left out
])
def test_argoverse1_bad_input(tmp_path, fault, named):
    fault(write_argoverse1(tmp_path, "log-1"))
    with pytest.raises(SelfdError, match=named):
        list(argoverse.iter_samples(tmp_path, image_size=SIZE))


def test_argoverse2_bad_input_and_wrong_root(tmp_path):
    log = write_argoverse2(tmp_path, "log-2")
    _nan_av2_pose(log)
    with pytest.raises(SelfdError, match="city_SE3_egovehicle.feather: NaN"):
        list(argoverse.iter_samples(tmp_path, image_size=SIZE))
    write_argoverse2(tmp_path, "log-2")  # good poses again, now an annotation column missing
    table = feather.read_table(log / "annotations.feather").drop_columns(["track_uuid"])
    feather.write_feather(table, log / "annotations.feather")
    with pytest.raises(SelfdError, match=r"annotations\.feather: missing column\(s\) \['track_uuid'\]"):
        list(argoverse.iter_samples(tmp_path, image_size=SIZE))
    with pytest.raises(SelfdError, match="no Argoverse log"):
        list(argoverse.iter_samples(log / "map", image_size=SIZE))


# --- Waymo ----------------------------------------------------------------------------------

def test_waymo_straight_turn_tags_agents(tmp_path):
    write_waymo(tmp_path, "seg-straight")
    write_waymo(tmp_path, "seg-left", drive=LEFT_TURN, time_of_day="Night", weather="rain",
                location="location_phx")
    samples = list(waymo.iter_samples(tmp_path, image_size=SIZE))
    straight = [s for s in samples if s.meta["scene"] == "seg-straight"]
    left = [s for s in samples if s.meta["scene"] == "seg-left"]
    assert len(straight) == len(left) == 4 and waymo.count(tmp_path) == 8
    for s in straight:
        check_straight(s, "waymo")
        assert (s.meta["split"], s.meta["city"], s.meta["time_of_day"], s.meta["weather"]) == (
            "waymo", "sf", "day", "clear")
    check_parked_car(straight[0], 10.0)
    check_parked_car(straight[2], 5.0)
    # the FRONT camera (1) is used: fixture image seeds are frame + 100 * camera
    expected = decode_jpeg(jpeg(0 + 100), "front", SIZE)
    np.testing.assert_array_equal(straight[0].image, expected)
    assert all(s.command == LEFT for s in left)
    assert {(s.meta["city"], s.meta["time_of_day"], s.meta["weather"]) for s in left} == {("phx", "night", "rain")}


def _rewrite(path, edit):
    rows = pq.read_table(path).to_pylist()
    edit(rows)
    pq.write_table(pa.Table.from_pylist(rows), path)


@pytest.mark.parametrize("fault, named", [
    (lambda r: (r / "stats" / "seg.parquet").unlink(), r"stats/seg\.parquet: missing Waymo stats"),
    (lambda r: _rewrite(r / "vehicle_pose" / "seg.parquet", lambda rows: rows[4].update(
        {"[VehiclePoseComponent].world_from_vehicle.transform": [float("nan")] * 16})),
     r"vehicle_pose/seg\.parquet: NaN"),
    (lambda r: _rewrite(r / "camera_image" / "seg.parquet", lambda rows: rows[0].update(
        {"[CameraImageComponent].image": jpeg(1)[:300]})), r"camera_image/seg\.parquet .*truncated JPEG"),
    (lambda r: (r / "camera_image" / "seg.parquet").write_bytes(b"PAR1 nonsense"), "not a readable parquet"),
])
def test_waymo_bad_input(tmp_path, fault, named):
    write_waymo(tmp_path, "seg")
    fault(tmp_path)
    with pytest.raises(SelfdError, match=named):
        list(waymo.iter_samples(tmp_path, image_size=SIZE))


def test_waymo_wrong_root(tmp_path):
    with pytest.raises(SelfdError, match="no camera_image/"):
        list(waymo.iter_samples(tmp_path, image_size=SIZE))


# --- video ----------------------------------------------------------------------------------

def test_video_sampling_and_skips(tmp_path):
    write_video(tmp_path / "a.mp4", seconds=3.0)  # 30 frames at 10 fps -> t = 0, 0.5, ..., 2.5
    write_video(tmp_path / "sub" / "b.mp4", seconds=2.0)
    truncate(write_video(tmp_path / "c.mp4", seconds=3.0), 0.5)
    (tmp_path / "notes.txt").write_text("not a video")
    scan = video.VideoScan()
    samples = list(video.iter_samples(tmp_path, split="web", image_size=SIZE, fps=2.0, scan=scan))
    assert len(samples) == 6 + 4 == scan.frames
    assert (scan.files, scan.read, [p.split("/")[-1] for p, _ in scan.skipped]) == (3, 2, ["c.mp4"])
    assert scan.seconds == pytest.approx(5.0)
    s = samples[1]
    assert s.image.shape == (45, 80, 3) and s.waypoints is None and s.agents is None
    assert (s.speed, s.command) == (0.0, FORWARD)
    assert {k: s.meta[k] for k in ("dataset", "scene", "frame", "labelled")} == {
        "dataset": "web", "scene": "a.mp4", "frame": 1, "labelled": False}
    assert s.meta["timestamp"] == pytest.approx(0.5)


def test_video_max_hours(tmp_path):
    write_video(tmp_path / "a.mp4", seconds=3.0)
    write_video(tmp_path / "b.mp4", seconds=3.0)
    samples = list(video.iter_samples(tmp_path, image_size=SIZE, max_hours=4.0 / 3600))
    assert len(samples) == 6 + 2  # all of a.mp4, then b.mp4's first second


def test_video_cut_mkv_keeps_its_frames(tmp_path):
    truncate(write_video(tmp_path / "y.mkv", seconds=3.0), 0.4)  # mkv's index is up front
    scan = video.VideoScan()
    samples = list(video.iter_samples(tmp_path, image_size=SIZE, scan=scan))
    assert 0 < len(samples) < 6 and scan.truncated == [str(tmp_path / "y.mkv")] and not scan.skipped


def test_video_none_readable(tmp_path):
    (tmp_path / "x.mp4").write_bytes(b"\x00" * 1000)
    truncate(write_video(tmp_path / "y.avi", seconds=1.0), 0.02)
    with pytest.raises(SelfdError, match="none of the 2 video files is readable"):
        list(video.iter_samples(tmp_path, image_size=SIZE))
    with pytest.raises(SelfdError, match="x.mp4: not a directory"):
        list(video.iter_samples(tmp_path / "x.mp4", image_size=SIZE))
    (tmp_path / "empty").mkdir()
    with pytest.raises(SelfdError, match="empty: no video files"):
        list(video.iter_samples(tmp_path / "empty", image_size=SIZE))


# --- shared pieces --------------------------------------------------------------------------

def test_pose_track_interpolates_yaw_across_pi():
    track = PoseTrack([0.0, 1.0], [[0, 0], [1, 0]], [math.pi - 0.1, -math.pi + 0.1], source="t")
    _, yaw = track.at([0.5])
    assert math.cos(yaw[0]) == pytest.approx(-1.0)  # through pi, not through 0


def test_jpeg_reduced_decode_matches_size():
    data = cv2.imencode(".jpg", np.full((900, 1600, 3), 90, np.uint8))[1].tobytes()
    assert jpeg_size(data) == (1600, 900)
    image = decode_jpeg(data, "x.jpg", (400, 225))
    assert image.shape == (225, 400, 3) and abs(int(image.mean()) - 90) <= 2
    assert decode_jpeg(data, "x.jpg", (500, 300)).shape == (300, 500, 3)


def test_get_adapter():
    assert get_adapter("waymo") is waymo
    with pytest.raises(SelfdError, match="unknown dataset adapter"):
        get_adapter("kitti")
