"""The road network: the graph of intersections and road segments, its directed lanes,
turning paths through intersections, and routes.

Directed edge de = 2 * e + d runs along road e from node u to v (d = 0) or v to u (d = 1).
Its lane centre is offset half a lane to the right of the road centre for right-hand
traffic and to the left for left-hand traffic.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from selfd.data.schema import FORWARD, LEFT, RIGHT

if TYPE_CHECKING:
    from selfd.world.town import Town, TownConfig

DS = 0.5  # metres between route path samples
FORWARD_DEG = 30.0  # |heading change| below this through an intersection is FORWARD


# ---- road graph ----

@dataclass
class RoadGraph:
    nodes: np.ndarray  # V x 2 intersection centres
    edges: np.ndarray  # E x 2 int (u, v)
    polylines: list[np.ndarray]  # E centre lines from node u to node v, ~1 m spacing
    radius: np.ndarray  # V: distance from a node to where its lanes and markings begin

    def degree(self) -> np.ndarray:
        return np.bincount(self.edges.ravel(), minlength=len(self.nodes))

    def is_connected(self) -> bool:
        return _connected(len(self.nodes), self.edges)

    def lane_span(self, e: int) -> tuple[np.ndarray, float, float]:
        """Road e's centre line and the arc-length range between its two intersections."""
        poly = self.polylines[e]
        u, v = self.edges[e]
        return poly, float(self.radius[u]), float(arc_length(poly)[-1] - self.radius[v])


def _connected(n: int, edges: np.ndarray) -> bool:
    adj = [[] for _ in range(n)]
    for u, v in edges:
        adj[u].append(v)
        adj[v].append(u)
    seen, todo = {0}, [0]
    while todo:
        for m in adj[todo.pop()]:
            if m not in seen:
                seen.add(m)
                todo.append(m)
    return len(seen) == n


def road_graph(cfg: TownConfig, rng: np.random.Generator) -> RoadGraph:
    """A jittered grid of intersections; irregular towns lose some edges and bend more roads."""
    bx, by = cfg.blocks
    irregular = cfg.style == "irregular"
    xs = np.concatenate([[0.0], np.cumsum(rng.uniform(*cfg.block_size, bx))])
    ys = np.concatenate([[0.0], np.cumsum(rng.uniform(*cfg.block_size, by))])
    nodes = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    nodes += rng.uniform(-1, 1, nodes.shape) * cfg.block_size[0] * (0.11 if irregular else 0.03)
    ids = np.arange(len(nodes)).reshape(bx + 1, by + 1)
    edges = np.concatenate([np.stack([ids[:-1].ravel(), ids[1:].ravel()], 1),
                            np.stack([ids[:, :-1].ravel(), ids[:, 1:].ravel()], 1)])
    if irregular:
        edges = _remove_edges(edges, len(nodes), round(0.2 * len(edges)), rng)
    straight = [_centre_line(nodes[u], nodes[v]) for u, v in edges]
    graph = RoadGraph(nodes, edges, straight, np.zeros(len(nodes)))
    graph.radius = _node_radius(graph, cfg.half_width)  # bends keep the ends straight: radius holds
    curve_p = min(1.0, cfg.curve_fraction * (2.0 if irregular else 1.0))
    for e, (u, v) in enumerate(edges):
        if rng.random() < curve_p:
            bend = rng.uniform(0.1, 0.2) * rng.choice([-1, 1])
            flat = (graph.radius[u] + 2.0, graph.radius[v] + 2.0)
            graph.polylines[e] = _centre_line(nodes[u], nodes[v], bend, flat)
    return graph


def _remove_edges(edges: np.ndarray, n: int, count: int, rng: np.random.Generator) -> np.ndarray:
    """Drop edges at 4-way crossings (making T junctions) while every node keeps >= 2 roads,
    a third of the 4-way crossings remain and the town stays connected."""
    keep = np.ones(len(edges), bool)
    min_four = max(1, int(np.sum(np.bincount(edges.ravel(), minlength=n) == 4)) // 3)
    for e in rng.permutation(len(edges)):
        deg = np.bincount(edges[keep].ravel(), minlength=n)
        ends = deg[edges[e]]
        if count == 0:
            break
        if min(ends) < 3 or max(ends) < 4 or np.sum(deg == 4) - np.sum(ends == 4) < min_four:
            continue
        trial = keep.copy()
        trial[e] = False
        if _connected(n, edges[trial]):
            keep, count = trial, count - 1
    return edges[keep]


def _centre_line(a: np.ndarray, b: np.ndarray, bend: float = 0.0,
                 flat: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Points ~1 m apart from a to b. A bent one is straight for flat metres at each end (so its
    intersections keep their geometry) and bulges sideways by A sin^2 in between, A = bend x the
    bent length, capped so that the curve radius stays above ~20 m."""
    length = float(np.linalg.norm(b - a))
    s = np.linspace(0, length, max(2, int(length) + 1))[:, None]
    span = max(length - flat[0] - flat[1], 1e-6)
    amplitude = np.sign(bend) * min(abs(bend) * span, span ** 2 / (2 * np.pi ** 2 * 20.0))
    u = np.clip((s - flat[0]) / span, 0, 1)
    chord = (b - a) / length
    return a + s * chord + amplitude * np.sin(np.pi * u) ** 2 * np.array([-chord[1], chord[0]])


def _end_direction(poly: np.ndarray, at_start: bool) -> np.ndarray:
    d = poly[1] - poly[0] if at_start else poly[-2] - poly[-1]
    return d / np.linalg.norm(d)


def _node_radius(graph: RoadGraph, half_width: float) -> np.ndarray:
    """Far enough out that the mouths of neighbouring roads (and their crosswalks) do not overlap."""
    angles = [[] for _ in graph.nodes]
    for (u, v), poly in zip(graph.edges, graph.polylines):
        for node, d in ((u, _end_direction(poly, True)), (v, _end_direction(poly, False))):
            angles[node].append(np.arctan2(d[1], d[0]))
    radius = np.zeros(len(graph.nodes))
    for n, a in enumerate(angles):
        a = np.sort(a)
        gaps = np.diff(np.concatenate([a, a[:1] + 2 * np.pi]))
        theta = np.clip(gaps.min(), np.radians(50), np.pi)
        radius[n] = half_width / np.tan(theta / 2) + 4.0
    return radius


def arc_length(poly: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))])


def _points_at(poly: np.ndarray, s: np.ndarray, s_new: np.ndarray) -> np.ndarray:
    """Points at arc lengths s_new along a polyline whose vertices lie at arc lengths s."""
    return np.stack([np.interp(s_new, s, poly[:, 0]), np.interp(s_new, s, poly[:, 1])], -1)


def resample(poly: np.ndarray, s_new: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points at arc lengths s_new along a polyline, and unit left normals there."""
    s = arc_length(poly)
    pts = _points_at(poly, s, s_new)
    seg = np.clip(np.searchsorted(s, s_new, side="right") - 1, 0, len(poly) - 2)
    tangent = poly[seg + 1] - poly[seg]
    tangent /= np.linalg.norm(tangent, axis=-1, keepdims=True)
    return pts, np.stack([-tangent[:, 1], tangent[:, 0]], -1)


# ---- lanes and routes ----

def command_for_turn(dyaw: float) -> int:
    """Maneuver label of a heading change (radians, counter-clockwise positive)."""
    dyaw = (dyaw + np.pi) % (2 * np.pi) - np.pi
    if abs(dyaw) < np.radians(FORWARD_DEG):
        return FORWARD
    return LEFT if dyaw > 0 else RIGHT


def _heading(p: np.ndarray) -> float:
    return float(np.arctan2(p[1], p[0]))


class LaneGraph:
    """The directed lanes of a town and the turning paths between them."""

    def __init__(self, town: Town):
        g, cfg = town.graph, town.config
        keep = -1.0 if town.handedness == "right" else 1.0
        self.tail = g.edges.repeat(2, 0)[:, 0].copy()
        self.head = g.edges.repeat(2, 0)[:, 1].copy()
        self.tail[1::2], self.head[1::2] = g.edges[:, 1], g.edges[:, 0]
        self.lanes = []
        for de in range(2 * len(g.edges)):
            base = g.polylines[de // 2] if de % 2 == 0 else g.polylines[de // 2][::-1]
            s0, s1 = g.radius[self.tail[de]], arc_length(base)[-1] - g.radius[self.head[de]]
            pts, normal = resample(base, np.append(np.arange(s0, s1, DS), s1))
            self.lanes.append(pts + keep * cfg.lane_width / 2 * normal)
        self.out = [np.flatnonzero(self.tail == n) for n in range(len(g.nodes))]
        self._turns = lru_cache(maxsize=None)(self._turn)

    def __len__(self) -> int:
        return len(self.lanes)

    def options(self, de: int) -> np.ndarray:
        """Directed edges leaving de's head node, U-turn excluded."""
        out = self.out[self.head[de]]
        return out[out != (de ^ 1)]

    def turn(self, de_in: int, de_out: int) -> tuple[np.ndarray, int]:
        """Path from the end of lane de_in to the start of lane de_out, and its command."""
        return self._turns(de_in, de_out)

    def _turn(self, de_in: int, de_out: int) -> tuple[np.ndarray, int]:
        a, b = self.lanes[de_in], self.lanes[de_out]
        p0, p3 = a[-1], b[0]
        d0 = (a[-1] - a[-2]) / np.linalg.norm(a[-1] - a[-2])
        d3 = (b[1] - b[0]) / np.linalg.norm(b[1] - b[0])
        chord = float(np.linalg.norm(p3 - p0))
        k = 0.4 * chord  # handle length: close to a circular arc for a right angle
        t = np.linspace(0, 1, max(4, int(np.ceil(chord / 0.25))))[:, None]
        p1, p2 = p0 + k * d0, p3 - k * d3
        pts = (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t ** 2 * p2 + t ** 3 * p3
        return pts, command_for_turn(_heading(d3) - _heading(d0))

    def random_route(self, rng: np.random.Generator, n_edges: int, start: int | None = None) -> list[int]:
        """n_edges directed edges, each a random non-U-turn successor of the one before."""
        route = [int(rng.integers(len(self))) if start is None else start]
        while len(route) < n_edges:
            route.append(int(rng.choice(self.options(route[-1]))))
        return route


@dataclass(frozen=True)
class Maneuver:
    """One intersection on a path: arc-length range of its turning path, command, node."""

    s_entry: float
    s_exit: float
    command: int
    node: int


def nearest_samples(s0: np.ndarray, count: np.ndarray, s: np.ndarray) -> list[int]:
    """Path.index for many paths at once (path k: first sample at arc length s0[k], count[k]
    samples): the sample nearest s[k] on each. np.rint rounds half to even, as round() does."""
    return np.minimum(np.maximum(np.rint((s - s0) / DS), 0), count - 1).astype(int).tolist()


class Path:
    """A route as a centre line sampled every DS metres; the arc length of sample i is
    s0 + i * DS, measured from where the route began (it stays valid when the front is trimmed).
    Its tangent, heading and curvature per sample are computed when first read after the
    samples change: a vehicle's planning step appends and trims several times before that."""

    def __init__(self, lanes: LaneGraph, de: int, s_start: float = 0.0):
        self.lanes, self.edges, self.maneuvers = lanes, [de], []
        lane = lanes.lanes[de]
        i = min(int(s_start / DS), len(lane) - 2)
        self.s0, self.xy, self._geom = 0.0, lane[i:i + 1].copy(), None
        self._append(lane[i + 1:])

    @property
    def tangent(self) -> np.ndarray:
        return self._geometry()[0]

    @property
    def heading(self) -> np.ndarray:
        return self._geometry()[1]

    @property
    def curvature(self) -> np.ndarray:
        return self._geometry()[2]

    @property
    def end_s(self) -> float:
        return self.s0 + (len(self.xy) - 1) * DS

    def index(self, s: float) -> int:
        """The sample nearest arc length s (the first or last beyond the ends)."""
        return min(max(int(round((s - self.s0) / DS)), 0), len(self.xy) - 1)

    def extend(self, de: int) -> None:
        """Append the turn into directed edge de (a successor of the last edge) and its lane."""
        turn, command = self.lanes.turn(self.edges[-1], de)
        s_entry = self.end_s
        self._append(turn)
        self.maneuvers.append(Maneuver(s_entry, self.end_s, command, int(self.lanes.head[self.edges[-1]])))
        self._append(self.lanes.lanes[de])
        self.edges.append(de)

    def trim(self, s_keep: float) -> None:
        """Forget samples before arc length s_keep."""
        k = self.index(s_keep)
        if k > 0:
            self.xy, self.s0, self._geom = self.xy[k:], self.s0 + k * DS, None
            self.maneuvers = [m for m in self.maneuvers if m.s_exit >= self.s0]

    def _append(self, pts: np.ndarray) -> None:
        pts = np.vstack([self.xy[-1:], pts])
        s = arc_length(pts)
        n = int(s[-1] / DS)
        if n:
            self.xy, self._geom = np.vstack([self.xy, _points_at(pts, s, DS * np.arange(1, n + 1))]), None

    def _geometry(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tangent, heading, curvature) of the current samples, cached until they change."""
        if self._geom is None:
            self._geom = path_geometry(self.xy)
        return self._geom


def path_geometry(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit tangents, headings and curvature (smoothed over 5 samples) of samples DS apart."""
    if len(xy) < 2:
        return np.array([[1.0, 0.0]]), np.zeros(1), np.zeros(1)
    d = np.gradient(xy, axis=0)
    tangent = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    heading = np.arctan2(tangent[:, 1], tangent[:, 0])
    kappa = np.gradient(np.unwrap(heading)) / DS
    return tangent, heading, np.convolve(kappa, np.ones(5) / 5, mode="same")
