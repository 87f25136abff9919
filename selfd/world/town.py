"""Procedural towns: a road graph of intersections joined by (some curved) two-lane roads
(built in routes.py), its ground raster (road, sidewalk, kerb, lane markings, crosswalks) and
the static boxes beside it.

A road is, from its centre line outwards: one driving lane per direction, a parking strip,
a kerb, a sidewalk; buildings and trees stand behind the sidewalk. A seed fixes the town.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from selfd.errors import SelfdError
from selfd.world.routes import RoadGraph, arc_length, resample, road_graph
from selfd.world.scene import (BUILDING, CROSSWALK, GRASS, KERB, MARKING, POLE, ROAD, SIDEWALK,
                               TREE, VEHICLE, Boxes, GroundMap)

SHIFT = 3  # cv2 sub-pixel bits
MARKING_WIDTH = 0.15  # metres
DASH, DASH_GAP = 3.0, 5.0  # centre line pattern, metres


class TownError(SelfdError):
    """A bad town configuration."""


@dataclass(frozen=True)
class TownConfig:
    seed: int = 0
    style: str = "grid"  # "grid" (jittered) | "irregular" (edges removed, nodes moved, curves)
    blocks: tuple[int, int] = (4, 4)
    block_size: tuple[float, float] = (45.0, 80.0)  # metres, drawn per row / column
    lane_width: float = 3.5  # one lane per direction
    parking_width: float = 2.2  # parking strip at each kerb (0: no parked cars)
    sidewalk_width: float = 3.0
    curve_fraction: float = 0.15  # fraction of road segments that bend
    building_density: float = 0.8  # probability a lot holds a building
    tree_density: float = 0.5
    parked_density: float = 0.35  # probability a parking slot holds a car
    light_spacing: float = 30.0  # metres between street lights along a road
    handedness: str = "right"  # "right" | "left" (Singapore) hand traffic
    resolution: float = 0.15  # metres per ground pixel

    def validate(self) -> None:
        densities = (self.curve_fraction, self.building_density, self.tree_density, self.parked_density)
        problems = [
            (self.style not in ("grid", "irregular"), f"style must be grid|irregular, got {self.style!r}"),
            (self.handedness not in ("right", "left"),
             f"handedness must be right|left, got {self.handedness!r}"),
            (min(self.blocks) < 1, f"blocks must be >= 1, got {self.blocks}"),
            (not 35.0 <= self.block_size[0] <= self.block_size[1],
             f"block_size needs 35 <= lo <= hi, got {self.block_size}"),
            (not 0.02 <= self.resolution <= 0.5, f"resolution must be in [0.02, 0.5], got {self.resolution}"),
            (self.lane_width < 2.5, f"lane_width must be >= 2.5, got {self.lane_width}"),
            (min(self.parking_width, self.sidewalk_width) < 0, "parking and sidewalk widths must be >= 0"),
            (not all(0 <= d <= 1 for d in densities),
             f"curve_fraction and densities must be in [0, 1], got {densities}"),
            (self.light_spacing <= 0, f"light_spacing must be > 0, got {self.light_spacing}"),
        ]
        for bad, message in problems:
            if bad:
                raise TownError(f"TownConfig: {message}")

    @property
    def half_width(self) -> float:
        """Road centre line to kerb."""
        return self.lane_width + self.parking_width


@dataclass
class Town:
    config: TownConfig
    graph: RoadGraph
    ground: GroundMap
    boxes: Boxes  # buildings, trees, parked vehicles, street-light poles
    lights: np.ndarray  # N x 2 street-light positions

    @property
    def handedness(self) -> str:
        return self.config.handedness

    @property
    def parked(self) -> Boxes:
        keep = self.boxes.kind == VEHICLE
        return Boxes(*(getattr(self.boxes, f)[keep] for f in ("xy", "yaw", "size", "kind", "color")))

    def material_at(self, xy: np.ndarray) -> np.ndarray:
        """Material ids under world points (..., 2); outside the raster is grass."""
        g = self.ground
        cr = np.round((np.asarray(xy, np.float64) - g.origin) / g.resolution).astype(np.int64)
        h, w = g.materials.shape
        inside = (cr[..., 0] >= 0) & (cr[..., 0] < w) & (cr[..., 1] >= 0) & (cr[..., 1] < h)
        out = np.full(cr.shape[:-1], GRASS, np.uint8)
        out[inside] = g.materials[cr[inside][:, 1], cr[inside][:, 0]]
        return out


def make_town(cfg: TownConfig) -> Town:
    cfg.validate()
    rng = np.random.default_rng(cfg.seed)
    graph = road_graph(cfg, rng)
    ground = _rasterize(graph, cfg)
    boxes, lights = _place_objects(graph, ground, cfg, rng)
    return Town(cfg, graph, ground, boxes, lights)


def _px(xy: np.ndarray, ground: GroundMap) -> np.ndarray:
    return np.round((xy - ground.origin) / ground.resolution * (1 << SHIFT)).astype(np.int32)


# ---- ground raster ----

def _rasterize(graph: RoadGraph, cfg: TownConfig) -> GroundMap:
    res, hw = cfg.resolution, cfg.half_width
    margin = hw + cfg.sidewalk_width + 30.0
    lo = np.min([p.min(0) for p in graph.polylines], 0) - margin
    hi = np.max([p.max(0) for p in graph.polylines], 0) + margin
    w, h = np.ceil((hi - lo) / res).astype(int) + 1
    ground = GroundMap(np.full((h, w), GRASS, np.uint8), (float(lo[0]), float(lo[1])), res)
    mat = ground.materials
    lines = [_px(p, ground) for p in graph.polylines]
    for material, half in ((SIDEWALK, hw + cfg.sidewalk_width), (ROAD, hw)):
        cv2.polylines(mat, lines, False, material, max(1, round(2 * half / res)), cv2.LINE_8, SHIFT)
        radius = round(half / res * (1 << SHIFT))
        for c in _px(graph.nodes, ground):
            cv2.circle(mat, tuple(int(v) for v in c), radius, material, -1, cv2.LINE_8, SHIFT)
    k = 2 * max(1, round(0.25 / res)) + 1
    near_road = cv2.dilate((mat == ROAD).astype(np.uint8), np.ones((k, k), np.uint8)) > 0
    mat[near_road & (mat == SIDEWALK)] = KERB
    thick = max(1, round(MARKING_WIDTH / res))
    markings = [_px(p, ground) for p in _marking_lines(graph, cfg)]
    cv2.polylines(mat, markings, False, MARKING, thick, cv2.LINE_8, SHIFT)
    cv2.fillPoly(mat, [_px(p, ground) for p in _crosswalk_stripes(graph, hw)], CROSSWALK, cv2.LINE_8, SHIFT)
    return ground


def _marking_lines(graph: RoadGraph, cfg: TownConfig) -> list[np.ndarray]:
    """Dashed centre line splitting the two directions, solid lines at the lane edges."""
    out = []
    edge_offset = cfg.lane_width if cfg.parking_width > 0 else cfg.half_width - 0.3
    for e in range(len(graph.edges)):
        poly, s0, s1 = graph.lane_span(e)
        if s1 - s0 < 1.0:
            continue
        for start in np.arange(s0, s1 - 0.5, DASH + DASH_GAP):
            out.append(resample(poly, np.linspace(start, min(start + DASH, s1), 4))[0])
        pts, normal = resample(poly, np.linspace(s0, s1, max(2, int(s1 - s0) + 1)))
        out += [pts + normal * edge_offset, pts - normal * edge_offset]
    return out


def _crosswalk_stripes(graph: RoadGraph, hw: float) -> list[np.ndarray]:
    """Zebra stripes 3 m long across each road's mouth at junctions of 3 or more roads."""
    deg, stripes = graph.degree(), []
    lateral = np.arange(-hw + 0.5, hw - 0.25, 1.0)
    for (u, v), poly in zip(graph.edges, graph.polylines):
        for node, line in ((u, poly), (v, poly[::-1])):
            if deg[node] < 3:
                continue
            (c,), (n,) = resample(line, np.array([graph.radius[node] - 2.0]))
            t = np.array([n[1], -n[0]])
            for y in lateral:
                m = c + n * y
                stripes.append(np.array([m - 1.5 * t - 0.25 * n, m + 1.5 * t - 0.25 * n,
                                         m + 1.5 * t + 0.25 * n, m - 1.5 * t + 0.25 * n]))
    return stripes


# ---- static objects ----

FACADES = np.array([[190, 180, 165], [150, 140, 130], [200, 195, 185], [120, 110, 100],
                    [170, 120, 95], [210, 205, 200], [100, 105, 115], [160, 150, 110]], np.uint8)
CAR_PAINT = np.array([[230, 230, 230], [25, 25, 30], [150, 150, 155], [160, 30, 30],
                      [30, 60, 140], [200, 200, 205], [70, 75, 80], [120, 90, 50]], np.uint8)


class _Occupancy:
    """Coarse free-space grid so that buildings and trees avoid roads, sidewalks and each other."""

    def __init__(self, ground: GroundMap, cell: float = 0.5):
        paved = (ground.materials != GRASS).astype(np.uint8)
        h, w = paved.shape
        f = ground.resolution / cell
        small = cv2.resize(paved, (max(1, round(w * f)), max(1, round(h * f))), interpolation=cv2.INTER_AREA)
        self.grid = cv2.dilate((small > 0).astype(np.uint8), np.ones((3, 3), np.uint8))
        self.ground = GroundMap(self.grid, ground.origin, cell)

    def claim(self, corners: np.ndarray) -> bool:
        """Mark a footprint occupied if it is free (and inside the map); say whether it was."""
        px = _px(corners, self.ground)
        lo = px.min(0) >> SHIFT
        hi = (px.max(0) >> SHIFT) + 2
        h, w = self.grid.shape
        if lo.min() < 0 or hi[0] > w or hi[1] > h:
            return False
        patch = np.zeros((hi[1] - lo[1], hi[0] - lo[0]), np.uint8)
        cv2.fillPoly(patch, [px - (lo << SHIFT)], 1, cv2.LINE_8, SHIFT)
        view = self.grid[lo[1]:hi[1], lo[0]:hi[0]]
        if (view & patch).any():
            return False
        view |= patch
        return True


def _rect(c: np.ndarray, t: np.ndarray, length: float, width: float) -> np.ndarray:
    a, b = t * length / 2, np.array([-t[1], t[0]]) * width / 2
    return np.array([c - a - b, c + a - b, c + a + b, c - a + b])


def _frame(poly: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point, unit tangent and unit left normal at arc length s."""
    (c,), (n,) = resample(poly, np.array([s]))
    return c, np.array([n[1], -n[0]]), n


class _Placer:
    """Lays out the static boxes along each side of each road, claiming free space."""

    def __init__(self, ground: GroundMap, cfg: TownConfig, rng: np.random.Generator):
        self.occ, self.cfg, self.rng = _Occupancy(ground), cfg, rng
        self.kerb = cfg.half_width + cfg.sidewalk_width  # centre line to the back of the sidewalk
        self.rows = []  # x, y, yaw, length, width, height, kind, colour index

    def add(self, c, t, size: tuple[float, float, float], kind: int, colour: int = 0, claim: bool = True):
        if claim and not self.occ.claim(_rect(c, t, *size[:2])):
            return
        self.rows.append((c[0], c[1], np.arctan2(t[1], t[0]), *size, kind, colour))

    def buildings(self, poly: np.ndarray, side: int) -> None:
        s, length, rng = 0.0, arc_length(poly)[-1], self.rng
        while s < length:
            front, depth = rng.uniform(8, 22), rng.uniform(8, 20)
            if rng.random() < self.cfg.building_density:
                c, t, n = _frame(poly, s + front / 2)
                off = self.kerb + rng.uniform(2, 7) + depth / 2
                self.add(c + n * side * off, t, (front, depth, rng.uniform(5, 28)), BUILDING, rng.integers(8))
            s += front + rng.uniform(0.5, 4)

    def trees(self, poly: np.ndarray, side: int) -> None:
        density, rng = self.cfg.tree_density, self.rng
        s, length = rng.uniform(2, 10) / max(density, 0.05), arc_length(poly)[-1]
        while s < length and density > 0:
            crown = rng.uniform(2.5, 5.0)
            c, t, n = _frame(poly, s)
            self.add(c + n * side * (self.kerb + 1.0 + crown / 2), t, (crown, crown, rng.uniform(4, 9)), TREE)
            s += rng.uniform(6, 14) / density

    def parked(self, poly: np.ndarray, s0: float, s1: float, side: int) -> None:
        """Cars in the parking strip, facing the way traffic flows on their side of the road."""
        cfg, rng = self.cfg, self.rng
        own_side = -1 if cfg.handedness == "right" else 1  # the u -> v lane's side of the centre line
        s = s0 + 5.0
        while cfg.parking_width >= 2.0 and s < s1 - 5.0:
            car = rng.uniform(4.0, 4.9)
            if s + car < s1 - 5.0 and rng.random() < cfg.parked_density:
                c, t, n = _frame(poly, s + car / 2)
                size = (car, rng.uniform(1.7, 1.95), rng.uniform(1.4, 1.8))
                self.add(c + n * side * (cfg.lane_width + cfg.parking_width / 2), t if side == own_side else -t,
                         size, VEHICLE, rng.integers(8), claim=False)
            s += car + rng.uniform(1.0, 3.0)

    def poles(self, poly: np.ndarray, s0: float, s1: float) -> None:
        """Street lights at the kerb, alternating sides."""
        for i, s in enumerate(np.arange(s0 + 3.0, s1 - 1.0, self.cfg.light_spacing)):
            c, t, n = _frame(poly, s)
            self.add(c + n * (1 if i % 2 else -1) * (self.cfg.half_width + 0.5), t, (0.25, 0.25, 7.0), POLE,
                     claim=False)


def _place_objects(graph: RoadGraph, ground: GroundMap, cfg: TownConfig,
                   rng: np.random.Generator) -> tuple[Boxes, np.ndarray]:
    placer = _Placer(ground, cfg, rng)
    spans = [graph.lane_span(e) for e in range(len(graph.edges))]
    for place in (placer.buildings, placer.trees):  # buildings first: trees fill the verges left
        for poly, _, _ in spans:
            place(poly, 1)
            place(poly, -1)
    for poly, s0, s1 in spans:
        placer.parked(poly, s0, s1, 1)
        placer.parked(poly, s0, s1, -1)
        placer.poles(poly, s0, s1)
    return _boxes(placer.rows, rng)


def _boxes(rows: list[tuple], rng: np.random.Generator) -> tuple[Boxes, np.ndarray]:
    a = np.array(rows, np.float64).reshape(-1, 8)
    kind, idx = a[:, 6].astype(np.int8), a[:, 7].astype(int)
    color = np.where((kind == BUILDING)[:, None], FACADES[idx], CAR_PAINT[idx])
    tree = rng.integers(0, 40, (len(a), 1))
    color = np.where((kind == TREE)[:, None], np.array([45, 100, 40]) + tree, color)
    color = np.where((kind == POLE)[:, None], np.array([90, 90, 95]), color).astype(np.uint8)
    boxes = Boxes(a[:, :2].astype(np.float32), a[:, 2].astype(np.float32),
                  a[:, 3:6].astype(np.float32), kind, color)
    return boxes, boxes.xy[kind == POLE].copy()
