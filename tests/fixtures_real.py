"""Writers of tiny datasets in the real on-disk formats (nuScenes, Argoverse 1/2, Waymo v2,
video), with ego motion known by construction: `Drive` gives the exact pose at any time.
Each scene has a parked car `parked_ahead` metres ahead of the ego at t = 0 and a pedestrian
(which no adapter may report as an agent)."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.feather as feather
import pyarrow.parquet as pq

IMAGE_SHAPE = (90, 160)  # H, W of fixture images
CAR = (4.5, 1.9)  # length, width of the parked car


@dataclass(frozen=True)
class Drive:
    """Constant speed and yaw rate (+ left) from (x0, y0) heading yaw0, in a world frame."""

    speed: float = 5.0
    yaw_rate: float = 0.0
    x0: float = 100.0
    y0: float = 50.0
    yaw0: float = 0.3

    def pose(self, t: float) -> tuple[float, float, float]:
        v, w, yaw = self.speed, self.yaw_rate, self.yaw0 + self.yaw_rate * t
        if abs(w) < 1e-12:
            return self.x0 + v * t * math.cos(yaw), self.y0 + v * t * math.sin(yaw), yaw
        return (self.x0 + v / w * (math.sin(yaw) - math.sin(self.yaw0)),
                self.y0 - v / w * (math.cos(yaw) - math.cos(self.yaw0)), yaw)

    def ahead(self, distance: float, t: float = 0.0) -> tuple[float, float]:
        x, y, yaw = self.pose(t)
        return x + distance * math.cos(yaw), y + distance * math.sin(yaw)


STRAIGHT = Drive()
LEFT_TURN = Drive(yaw_rate=0.25)  # radius 20 m: y(2.5 s) = 3.8 m


def quaternion(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]  # w, x, y, z


def to_local(point, pose) -> tuple[float, float]:
    dx, dy = point[0] - pose[0], point[1] - pose[1]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return c * dx + s * dy, -s * dx + c * dy


def jpeg(seed: int, shape=IMAGE_SHAPE) -> bytes:
    rng = np.random.default_rng(seed)
    h, w = shape
    image = np.zeros((h, w, 3), np.uint8)
    image[:, :, 0] = np.linspace(0, 255, w, dtype=np.uint8)[None]
    image[:, :, 1] = rng.integers(0, 255)
    image[h // 2:, :, 2] = 200  # ground half
    ok, data = cv2.imencode(".jpg", image)
    assert ok
    return data.tobytes()


def _times(duration: float, rate: float) -> list[float]:
    return [i / rate for i in range(int(round(duration * rate)) + 1)]


# --- nuScenes -------------------------------------------------------------------------------

@dataclass(frozen=True)
class NuScene:
    name: str
    location: str = "boston-seaport"
    description: str = "Straight drive, parked cars"
    drive: Drive = STRAIGHT
    duration: float = 4.0  # key frames every 0.5 s, CAM_FRONT sweeps at 12 Hz
    parked_ahead: float = 10.0


def write_nuscenes(root: Path, scenes: list[NuScene], version: str = "v1.0-mini") -> Path:
    t = {name: [] for name in ("scene", "sample", "sample_data", "ego_pose", "calibrated_sensor",
                               "sensor", "log", "sample_annotation", "instance", "category")}
    t["sensor"] = [{"token": "sensor-cam", "channel": "CAM_FRONT", "modality": "camera"},
                   {"token": "sensor-lidar", "channel": "LIDAR_TOP", "modality": "lidar"}]
    t["calibrated_sensor"] = [{"token": f"calib-{s['token']}", "sensor_token": s["token"],
                               "translation": [1.7, 0.0, 1.5], "rotation": quaternion(0.0),
                               "camera_intrinsic": []} for s in t["sensor"]]
    t["category"] = [{"token": "cat-car", "name": "vehicle.car", "description": ""},
                     {"token": "cat-ped", "name": "human.pedestrian.adult", "description": ""}]
    for n, scene in enumerate(scenes):
        _nuscenes_scene(root, t, scene, base_us=1_530_000_000_000_000 + n * 100_000_000)
    (root / version).mkdir(parents=True, exist_ok=True)
    for name, records in t.items():
        (root / version / f"{name}.json").write_text(json.dumps(records))
    return root


def _nuscenes_scene(root: Path, t: dict, scene: NuScene, base_us: int) -> None:
    s = scene.name
    t["log"].append({"token": f"log-{s}", "logfile": s, "vehicle": "n015", "date_captured": "2018-07-24",
                     "location": scene.location})
    keys = _times(scene.duration, 2.0)
    samples = [f"sample-{s}-{i}" for i in range(len(keys))]
    for i, tk in enumerate(keys):
        t["sample"].append({"token": samples[i], "timestamp": base_us + int(tk * 1e6), "scene_token": f"scene-{s}",
                            "prev": samples[i - 1] if i else "", "next": samples[i + 1] if i + 1 < len(keys) else ""})
    t["scene"].append({"token": f"scene-{s}", "log_token": f"log-{s}", "nbr_samples": len(keys), "name": s,
                       "description": scene.description, "first_sample_token": samples[0],
                       "last_sample_token": samples[-1]})
    for j, tc in enumerate(_times(scene.duration, 12.0)):
        key = j % 6 == 0
        x, y, yaw = scene.drive.pose(tc)
        pose_token, ts = f"pose-{s}-{j}", base_us + int(round(tc * 1e6))
        t["ego_pose"].append({"token": pose_token, "timestamp": ts, "rotation": quaternion(yaw),
                              "translation": [x, y, 0.0]})
        folder = "samples" if key else "sweeps"
        filename = f"{folder}/CAM_FRONT/{s}__CAM_FRONT__{ts}.jpg"
        if key:
            (root / filename).parent.mkdir(parents=True, exist_ok=True)
            (root / filename).write_bytes(jpeg(j))
        t["sample_data"].append({"token": f"sd-{s}-{j}", "sample_token": samples[min(round(tc * 2), len(keys) - 1)],
                                 "ego_pose_token": pose_token, "calibrated_sensor_token": "calib-sensor-cam",
                                 "timestamp": ts, "fileformat": "jpg", "is_key_frame": key, "height": 900,
                                 "width": 1600, "filename": filename, "prev": "", "next": ""})
        if key:  # a lidar key frame, which must not become a sample
            t["sample_data"].append({**t["sample_data"][-1], "token": f"sdl-{s}-{j}",
                                     "calibrated_sensor_token": "calib-sensor-lidar", "fileformat": "pcd",
                                     "filename": f"samples/LIDAR_TOP/{s}_{ts}.pcd.bin"})
    car, walker = scene.drive.ahead(scene.parked_ahead), scene.drive.ahead(5.0)
    for obj, category, xy, size in ((f"car-{s}", "cat-car", car, [CAR[1], CAR[0], 1.6]),
                                    (f"ped-{s}", "cat-ped", walker, [0.6, 0.6, 1.8])):
        anns = [f"ann-{obj}-{i}" for i in range(len(keys))]
        t["instance"].append({"token": obj, "category_token": category, "nbr_annotations": len(anns),
                              "first_annotation_token": anns[0], "last_annotation_token": anns[-1]})
        for i, ann in enumerate(anns):
            t["sample_annotation"].append({
                "token": ann, "sample_token": samples[i], "instance_token": obj, "visibility_token": "4",
                "attribute_tokens": [], "translation": [xy[0], xy[1], 0.8], "size": size,
                "rotation": quaternion(scene.drive.yaw0), "prev": "", "next": "",
                "num_lidar_pts": 10, "num_radar_pts": 0})


# --- Argoverse --------------------------------------------------------------------------------

BASE_NS = 315_966_070_000_000_000


def _argoverse_objects(drive: Drive, parked_ahead: float, t: float):
    """(id, local (x, y), local yaw) of the parked car and the pedestrian in the ego frame at t."""
    pose = drive.pose(t)
    car, walker = to_local(drive.ahead(parked_ahead), pose), to_local(drive.ahead(5.0), pose)
    return [("car-1", car, drive.yaw0 - pose[2]), ("ped-1", walker, 0.0)]


def write_argoverse1(root: Path, log_id: str, drive: Drive = STRAIGHT, duration: float = 4.0,
                     city: str = "PIT", parked_ahead: float = 10.0) -> Path:
    log = root / log_id
    for sub in ("poses", "ring_front_center", "per_sweep_annotations_amodal"):
        (log / sub).mkdir(parents=True, exist_ok=True)
    (log / "city_info.json").write_text(json.dumps({"city_name": city}))
    for i, tl in enumerate(_times(duration, 10.0)):  # lidar 10 Hz, camera 30 Hz (offset 5 ms)
        for tc in (tl, tl + 0.005 + 1 / 30, tl + 0.005 + 2 / 30) if tl < duration else (tl,):
            x, y, yaw = drive.pose(tc)
            ns = BASE_NS + int(round(tc * 1e9))
            (log / "poses" / f"city_SE3_egovehicle_{ns}.json").write_text(
                json.dumps({"rotation": quaternion(yaw), "translation": [x, y, 0.0]}))
            if tc != tl:
                (log / "ring_front_center" / f"ring_front_center_{ns}.jpg").write_bytes(jpeg(i))
        ns = BASE_NS + int(round(tl * 1e9))
        labels = [{"center": {"x": p[0], "y": p[1], "z": 0.8},
                   "rotation": dict(zip("wxyz", quaternion(yaw))), "length": CAR[0], "width": CAR[1],
                   "height": 1.6, "track_label_uuid": key, "timestamp": ns, "occlusion": 0,
                   "label_class": "VEHICLE" if key.startswith("car") else "PEDESTRIAN"}
                  for key, p, yaw in _argoverse_objects(drive, parked_ahead, tl)]
        (log / "per_sweep_annotations_amodal" / f"tracked_object_labels_{ns}.json").write_text(json.dumps(labels))
    return log


def write_argoverse2(root: Path, log_id: str, drive: Drive = STRAIGHT, duration: float = 4.0,
                     city: str = "MIA", parked_ahead: float = 10.0) -> Path:
    log = root / log_id
    cams = log / "sensors" / "cameras" / "ring_front_center"
    cams.mkdir(parents=True, exist_ok=True)
    (log / "map").mkdir(exist_ok=True)
    (log / "map" / f"log_map_archive_{log_id}____{city}_city_71958.json").write_text("{}")
    poses, boxes = [], []
    for i, tl in enumerate(_times(duration, 10.0)):
        ns = BASE_NS + int(round(tl * 1e9))
        x, y, yaw = drive.pose(tl)
        poses.append(dict(zip(("timestamp_ns", "qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m"),
                              (ns, *quaternion(yaw), x, y, 0.0))))
        (cams / f"{ns + 20_000_000}.jpg").write_bytes(jpeg(i))  # camera 20 ms after the sweep
        for key, p, yaw_local in _argoverse_objects(drive, parked_ahead, tl):
            boxes.append(dict(zip(("timestamp_ns", "track_uuid", "category", "length_m", "width_m",
                                   "height_m", "qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m",
                                   "num_interior_pts"),
                                  (ns, key, "REGULAR_VEHICLE" if key.startswith("car") else "PEDESTRIAN",
                                   *CAR, 1.6, *quaternion(yaw_local), *p, 0.8, 50))))
    feather.write_feather(pa.Table.from_pylist(poses), log / "city_SE3_egovehicle.feather")
    feather.write_feather(pa.Table.from_pylist(boxes), log / "annotations.feather")
    return log


# --- Waymo v2 ---------------------------------------------------------------------------------

def write_waymo(root: Path, segment: str, drive: Drive = STRAIGHT, duration: float = 4.0,
                time_of_day: str = "Day", weather: str = "sunny", location: str = "location_sf",
                parked_ahead: float = 10.0) -> Path:
    rows = {c: [] for c in ("camera_image", "vehicle_pose", "stats", "lidar_box")}
    for i, tf in enumerate(_times(duration, 10.0)):
        key = {"key.segment_context_name": segment, "key.frame_timestamp_micros": 1_550_000_000_000_000 + int(round(tf * 1e6))}
        x, y, yaw = drive.pose(tf)
        transform = np.eye(4)
        transform[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
        transform[:2, 3] = x, y
        rows["vehicle_pose"].append({**key, "[VehiclePoseComponent].world_from_vehicle.transform": transform.ravel().tolist()})
        for camera in (1, 2):  # FRONT and FRONT_LEFT
            rows["camera_image"].append({**key, "key.camera_name": camera, "[CameraImageComponent].image": jpeg(i + 100 * camera)})
        rows["stats"].append({**key, "[StatsComponent].time_of_day": time_of_day,
                              "[StatsComponent].location": location, "[StatsComponent].weather": weather})
        for obj, p, heading in _argoverse_objects(drive, parked_ahead, tf):
            box = "[LiDARBoxComponent]."
            rows["lidar_box"].append({**key, "key.laser_object_id": obj, box + "box.center.x": p[0],
                                      box + "box.center.y": p[1], box + "box.center.z": 0.8,
                                      box + "box.size.x": CAR[0], box + "box.size.y": CAR[1],
                                      box + "box.size.z": 1.6, box + "box.heading": heading,
                                      box + "type": 1 if obj.startswith("car") else 2})
    for component, records in rows.items():
        (root / component).mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pylist(records), root / component / f"{segment}.parquet")
    return root


# --- video ------------------------------------------------------------------------------------

def write_video(path: Path, seconds: float, fps: float = 10.0, size=(160, 90)) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    assert writer.isOpened()
    for i in range(int(round(seconds * fps))):
        frame = np.full((size[1], size[0], 3), (i * 7) % 255, np.uint8)
        cv2.putText(frame, str(i), (10, size[1] // 2), cv2.FONT_HERSHEY_SIMPLEX, 1, (255, 255, 255), 2)
        writer.write(frame)
    writer.release()
    return path


def truncate(path: Path, fraction: float = 0.5) -> Path:
    data = path.read_bytes()
    path.write_bytes(data[:int(len(data) * fraction)])
    return path
