"""Plain data shared by the town generator, the traffic simulation and the renderer.

World frame: x east, y north, metres, flat ground at z = 0. Yaw is counter-clockwise
from +x, radians.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Ground material ids in GroundMap.materials; the renderer colours them per city palette.
GRASS, SIDEWALK, ROAD, MARKING, KERB, CROSSWALK = range(6)
MATERIALS = ("grass", "sidewalk", "road", "marking", "kerb", "crosswalk")

# Kinds of vertical objects in Boxes.kind.
BUILDING, TREE, VEHICLE, POLE = range(4)


@dataclass
class GroundMap:
    """Top-down raster of the ground. Pixel (row, col) covers world point
    (x0 + col * resolution, y0 + row * resolution)."""

    materials: np.ndarray  # uint8 H x W of material ids
    origin: tuple[float, float]  # (x0, y0)
    resolution: float  # metres per pixel


@dataclass
class Boxes:
    """N upright boxes standing on the ground (buildings, tree crowns, vehicles, poles)."""

    xy: np.ndarray  # float32 N x 2, box centre
    yaw: np.ndarray  # float32 N
    size: np.ndarray  # float32 N x 3: length (along yaw), width, height
    kind: np.ndarray  # int8 N
    color: np.ndarray  # uint8 N x 3 RGB base colour (appearance may shade it)

    def __len__(self) -> int:
        return len(self.xy)

    @staticmethod
    def empty() -> "Boxes":
        return Boxes(np.zeros((0, 2), np.float32), np.zeros(0, np.float32),
                     np.zeros((0, 3), np.float32), np.zeros(0, np.int8), np.zeros((0, 3), np.uint8))

    @staticmethod
    def concat(parts: list["Boxes"]) -> "Boxes":
        parts = [p for p in parts if len(p)] or [Boxes.empty()]
        return Boxes(*(np.concatenate([getattr(p, f) for p in parts])
                       for f in ("xy", "yaw", "size", "kind", "color")))
