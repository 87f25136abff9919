"""Two-view geometry of monocular visual odometry on a driving camera of unknown calibration.

Camera frame (OpenCV): x right, y down, z forward. Ego frame (selfd): x forward, y left, z up.
The intrinsic is assumed (horizontal FOV, principal point at the centre, square pixels). From
the essential matrix we take the rotation (yaw) and the direction of travel, whose elevation
in the camera is the camera's pitch (a car moves parallel to the road). The metric step comes
from tracked road features mapped onto the ground through the assumed height and that pitch,
along the non-holonomic direction of a car (its heading turned by half the step's yaw).
"""
from __future__ import annotations

import cv2
import numpy as np

from selfd.core.camera import Camera

MIN_POINTS = 8  # the essential matrix needs five; RANSAC wants margin
MIN_GROUND = 4  # road features needed for a metric step
MAX_GROUND_RANGE = 25.0  # metres; farther road points map too coarsely to the ground


def intrinsic(width: int, height: int, hfov_deg: float) -> np.ndarray:
    """3 x 3 pinhole matrix of an assumed horizontal FOV, principal point at the image centre
    (the convention of selfd.core.camera.Camera)."""
    f = 0.5 * width / np.tan(np.radians(hfov_deg) / 2)
    return np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])


def relative_pose(p1: np.ndarray, p2: np.ndarray, k: np.ndarray,
                  threshold_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Essential matrix (RANSAC) + chirality check: (R, C, inliers) with X2 = R X1 + t, C = -R^T t
    the unit direction of camera 2's centre in camera 1 and the features consistent with them;
    None when the geometry is degenerate."""
    if len(p1) < MIN_POINTS:
        return None
    try:
        e, mask = cv2.findEssentialMat(p1, p2, k, cv2.RANSAC, 0.999, threshold_px)
    except cv2.error:  # the 5-point solver asserts on some degenerate samples (e.g. zero flow)
        return None
    if e is None or e.shape[0] < 3:
        return None
    count, r, t, mask = cv2.recoverPose(e[:3], p1, p2, k, mask=mask)
    if count < MIN_POINTS:
        return None
    return r, -r.T @ t.ravel(), mask.ravel() > 0


def pitch_of_travel(centre: np.ndarray) -> float:
    """Camera pitch (degrees, + looks down) implied by a direction of travel parallel to the road:
    the ego's forward axis is (0, -sin p, cos p) in the camera frame."""
    return float(np.degrees(np.arctan2(-centre[1], centre[2])))


def yaw_of_rotation(r: np.ndarray, pitch_deg: float) -> float:
    """Heading change about the road's normal of a camera rotation X2 = R X1."""
    p = np.radians(pitch_deg)
    forward, left = np.array([0.0, -np.sin(p), np.cos(p)]), np.array([-1.0, 0.0, 0.0])
    heading = r.T[:, 2]  # camera 2's optical axis in camera 1
    return float(np.arctan2(heading @ left, heading @ forward))


def ground_camera(width: int, height: int, hfov_deg: float, height_m: float, pitch_deg: float) -> Camera:
    """The assumed camera, its centre as the ego origin (the offset of a web camera is unknown)."""
    return Camera(width, height, fov_deg=hfov_deg, mount_height=height_m, pitch_deg=pitch_deg,
                  forward_offset=0.0)


def step_length(p1: np.ndarray, p2: np.ndarray, camera: Camera, dyaw: float) -> float:
    """Metric length of the step between two frames from road features (NaN when too few).

    A road point g seen at g1 (frame 1) and g2 (frame 2, ego frames) satisfies
    g1 = Rz(dyaw) g2 + s u with u the travel direction; the median of (g1 - Rz g2) . u is s.
    """
    below = (p1[:, 1] > camera.horizon_row + 0.1 * camera.height) & (p2[:, 1] > camera.horizon_row)
    if below.sum() < MIN_GROUND:
        return float("nan")
    g1, g2 = camera.pixel_to_ground(p1[below]), camera.pixel_to_ground(p2[below])
    near = np.isfinite(g1).all(1) & np.isfinite(g2).all(1) & (g1[:, 0] < MAX_GROUND_RANGE)
    if near.sum() < MIN_GROUND:
        return float("nan")
    c, s = np.cos(dyaw), np.sin(dyaw)
    rotated = g2[near] @ np.array([[c, s], [-s, c]])  # rows Rz g2
    u = np.array([np.cos(dyaw / 2), np.sin(dyaw / 2)])
    return consensus((g1[near] - rotated) @ u)


def consensus(values: np.ndarray, tolerance: float = 0.1) -> float:
    """1-D RANSAC: the median of the largest group of values within +-tolerance (+10 %) of one
    of them; robust when mis-tracked features (lane-marking edges, vehicles) are the majority."""
    support = np.abs(values[:, None] - values[None, :]) <= tolerance + 0.1 * np.abs(values[:, None])
    best = int(np.argmax(support.sum(1)))
    return float(np.median(values[support[best]]))


def predict_points(p1: np.ndarray, camera: Camera, dyaw: float, length: float,
                   far: float = 50.0) -> np.ndarray:
    """Where pixels p1 should be after a step (dyaw, length): the road under each pixel (or a
    point `far` metres along its ray, above the road) moved into the next ego frame and
    reprojected. LK starts from here, so fast motion stays within its reach."""
    rays = camera.rays(p1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(rays[:, 2] < -1e-9, -camera.mount_height / rays[:, 2], np.inf)
    t = np.minimum(t, far / np.linalg.norm(rays, axis=1))
    points = camera.position + rays * t[:, None]
    c, s = np.cos(dyaw), np.sin(dyaw)
    shifted = points[:, :2] - length * np.array([np.cos(dyaw / 2), np.sin(dyaw / 2)])
    moved = np.column_stack([shifted @ np.array([[c, -s], [s, c]]), points[:, 2]])  # rows Rz(-dyaw) x
    uv, depth = camera.project(moved)
    ok = np.isfinite(uv).all(1) & (depth > 0.1)
    return np.where(ok[:, None], uv, p1).astype(np.float32)


def compose(pose: np.ndarray, step: tuple[float, float, float]) -> np.ndarray:
    """(x, y, yaw) after moving by an ego-frame step (dx, dy, dyaw) from `pose`."""
    x, y, yaw = pose
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy, dyaw = step
    return np.array([x + c * dx - s * dy, y + s * dx + c * dy, yaw + dyaw])
