"""Pinhole front camera mounted on the ego vehicle (flat-ground world): the world renders
through it, the CIL planner projects with it and VO undoes it, so it lives on the ground floor.

Ego frame: x forward, y left, z up. The camera sits at (forward_offset, lateral_offset,
mount_height), pitched down by pitch_deg, square pixels, principal point at the centre.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class Camera:
    width: int
    height: int
    fov_deg: float = 70.0  # horizontal field of view
    mount_height: float = 1.5
    pitch_deg: float = 5.0  # positive looks down
    lateral_offset: float = 0.0  # +left
    forward_offset: float = 1.5

    @property
    def fx(self) -> float:
        return 0.5 * self.width / np.tan(np.radians(self.fov_deg) / 2)

    @property
    def cx(self) -> float:
        return (self.width - 1) / 2

    @property
    def cy(self) -> float:
        return (self.height - 1) / 2

    @property
    def position(self) -> np.ndarray:
        return np.array([self.forward_offset, self.lateral_offset, self.mount_height])

    @cached_property
    def axes(self) -> np.ndarray:
        """Rows: forward, right, down unit vectors of the camera in the ego frame."""
        p = np.radians(self.pitch_deg)
        return np.array([[np.cos(p), 0, -np.sin(p)], [0, -1, 0], [-np.sin(p), 0, -np.cos(p)]])

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ego-frame points (..., 3) -> pixel (u, v) (..., 2) and depth along the optical axis."""
        d = (np.asarray(points, dtype=np.float64) - self.position) @ self.axes.T
        depth = d[..., 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([self.fx * d[..., 1] / depth + self.cx,
                           self.fx * d[..., 2] / depth + self.cy], -1)
        return uv, depth

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """Pixel (..., 2) -> ray directions in the ego frame (..., 3), not normalised."""
        uv = np.asarray(uv, dtype=np.float64)
        a = np.stack([np.ones(uv.shape[:-1]), (uv[..., 0] - self.cx) / self.fx,
                      (uv[..., 1] - self.cy) / self.fx], -1)
        return a @ self.axes

    def pixel_to_ground(self, uv: np.ndarray) -> np.ndarray:
        """Pixel (..., 2) -> ego (x, y) where its ray meets the ground; NaN at/above the horizon."""
        r = self.rays(uv)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(r[..., 2] < -1e-9, -self.mount_height / r[..., 2], np.nan)
        return self.position[:2] + r[..., :2] * t[..., None]

    @cached_property
    def ground_grid(self) -> np.ndarray:
        """Every pixel's ground point, float32 H x W x 2 (NaN above the horizon); renderer's lookup."""
        v, u = np.mgrid[0:self.height, 0:self.width]
        return self.pixel_to_ground(np.stack([u, v], -1)).astype(np.float32)

    @property
    def horizon_row(self) -> float:
        """Image row of the horizon (may lie outside the image)."""
        return self.cy - self.fx * np.tan(np.radians(self.pitch_deg))
