"""Upright boxes and street-light heads of one frame as the renderer sees them: culled to the
view, in camera coordinates, with lit and hazed face colours, and in painter's order
(far to near, by separating lines between footprints). render_parts draws them.
"""
from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Callable

import numpy as np

from selfd.core.camera import Camera
from selfd.world.appearance import Lighting
from selfd.world.scene import VEHICLE, Boxes

LAMP = -1  # item kind of a street-light head (from the `lights` array)
LAMP_HEIGHT = 6.0
LAMP_POST = np.array([85.0, 85, 90])
LAMP_SIZE = np.array([0.4, 0.4, LAMP_HEIGHT])  # a street-light head as a box
NEAR = 0.3  # metres: faces are clipped at this depth
SHIFT = 4  # fixed-point bits of cv2 drawing coordinates
SCALE = float(1 << SHIFT)
HEAD_RGB = np.array([0.8, 0.77, 0.7])
HEAD_REACH = 30.0  # metres: a low beam lights the road to ~30 m
LAMP_RGB = np.array([1.15, 0.9, 0.6])  # sodium-ish street lights
SUN_AZIMUTH = 0.9  # world direction the sun shines from (faces toward it are brighter)
# Box corners 0-3 at the ground (local +x+y, -x+y, -x-y, +x-y), 4-7 above them; side face k
# joins corners k and k+1, its outward normal is yaw + (k+1) 90 deg.
CORNERS = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) / 2
NEXT = [1, 2, 3, 0]  # the corner after each
CAR_HEIGHT = 2.2  # vehicles up to this tall are a body (lower half) with a glass cabin on top


def headlight_gain(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Ego headlights' illumination 0..1 of ego-frame ground points: a low-beam cone ahead,
    fading with distance and cut off beyond HEAD_REACH."""
    dx = np.asarray(x, float) - 2.0  # from the front bumper
    d = np.hypot(dx, y)
    angle = np.arctan2(np.abs(y), np.maximum(dx, 0.1))
    beam = (np.exp(-(angle / 0.24) ** 2 - (d / HEAD_REACH) ** 2) * (dx > 0) * np.minimum(d / 3, 1)
            / (1 + (d / 16) ** 2))
    return np.minimum(1.3 * beam + 0.06 * np.exp(-d / 5) * (dx > -1), 1).astype(np.float32)


def haze(dist: np.ndarray, fog_distance: float, max_distance: float) -> np.ndarray:
    """Share of haze: exponential fog, forced to 1 toward the culling distance."""
    fade = np.minimum(np.maximum((dist - 0.75 * max_distance) / (0.25 * max_distance), 0), 1)
    return np.maximum(1 - np.exp(-dist / fog_distance), fade * fade * (3 - 2 * fade))


def hazed(color: np.ndarray, share: np.ndarray, sky: np.ndarray) -> np.ndarray:
    return color + (sky - color) * share[..., None]


def pair(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.stack([a, b], -1) for two float arrays of one shape, at a third of its overhead
    (a frame stacks a few each)."""
    out = np.empty(np.shape(a) + (2,))
    out[..., 0], out[..., 1] = a, b
    return out


def to_ego(pose: tuple[float, float, float], xy: np.ndarray) -> np.ndarray:
    c, s = np.cos(pose[2]), np.sin(pose[2])
    d = np.asarray(xy, float) - pose[:2]
    return pair(c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1])


def to_world(pose: tuple[float, float, float], xy: np.ndarray) -> np.ndarray:
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return pair(pose[0] + c * xy[..., 0] - s * xy[..., 1], pose[1] + s * xy[..., 0] + c * xy[..., 1])


def interval(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Min and max of the first 4 along the last axis (faster than .min/.max on tiny axes)."""
    a, b, c, d = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    return lowest(p), np.maximum(np.maximum(a, b), np.maximum(c, d))


def lowest(p: np.ndarray) -> np.ndarray:
    """interval(p)'s min alone."""
    return np.minimum(np.minimum(p[..., 0], p[..., 1]), np.minimum(p[..., 2], p[..., 3]))


class View:
    """A renderer's camera and culling distance: ego points -> camera coordinates -> pixels."""

    def __init__(self, camera: Camera, max_distance: float):
        self.camera, self.max_distance = camera, max_distance
        self.axes_t = np.ascontiguousarray(camera.axes.T)
        self._focal, self._centre = camera.fx * SCALE, np.array([camera.cx * SCALE, camera.cy * SCALE])

    def cam(self, pts: np.ndarray) -> np.ndarray:
        """Ego-frame points (..., 3) -> camera coordinates (depth, right, down)."""
        flat = (pts - self.camera.position).reshape(-1, 3)
        return np.dot(flat, self.axes_t).reshape(pts.shape)

    def uv(self, cam: np.ndarray) -> np.ndarray:
        """Camera coordinates (..., 3) with depth > 0 -> fixed-point pixels int32 (..., 2)."""
        with np.errstate(divide="ignore", invalid="ignore"):  # behind-camera points: never drawn
            uv = cam[..., 1:] * self._focal
            uv /= cam[..., :1]
            uv += self._centre
            np.minimum(np.maximum(uv, -1e6, out=uv), 1e6, out=uv)
            return uv.astype(np.int32, order="C")


@dataclass
class Items:
    """Culled boxes and lamps of one frame: ego-frame geometry and lit, hazed face colours."""

    kind: np.ndarray  # K
    foot: np.ndarray  # K x 4 x 2 ego-frame footprint corners
    height: np.ndarray  # K
    cam: np.ndarray  # K x 8 x 3 corners in camera coordinates (depth, right, down)
    uv: np.ndarray  # K x 8 x 2 fixed-point pixels
    visible: np.ndarray  # K x 5 faces
    color: np.ndarray  # K x 5 x 3 lit, hazed face colours
    light: np.ndarray  # K x 3 light gain at the item centre (for glass, lamps, trunks)
    haze: np.ndarray  # K x 5 haze share per face (index 4: the item centre)
    world: np.ndarray  # K x 2 centres, world frame (window patterns)
    dist: np.ndarray  # K


def cull_items(view: View, pose, boxes: Boxes, lights: np.ndarray, light: Lighting,
               pool_at: Callable[[np.ndarray], np.ndarray] | None) -> Items | None:
    """Boxes and lamps within max_distance and the field of view, with face colours;
    pool_at gives the street-light pool brightness at world points (None: no pools)."""
    m, cam, cam_xy = len(lights), view.camera, view.camera.position[:2]
    xy = np.concatenate([np.asarray(boxes.xy, float).reshape(-1, 2), lights])
    size = np.concatenate([np.asarray(boxes.size, float).reshape(-1, 3), LAMP_SIZE[None].repeat(m, 0)])
    rel = to_ego(pose, xy) - cam_xy
    dist = np.hypot(rel[:, 0], rel[:, 1])
    radius = 0.5 * np.hypot(size[:, 0], size[:, 1])
    half = np.radians(cam.fov_deg) / 2 + 0.1  # bounding circles touching the view cone
    keep = np.flatnonzero((dist - radius < view.max_distance) & (rel[:, 0] + radius > NEAR)
                          & (np.abs(rel[:, 1]) * np.cos(half) - rel[:, 0] * np.sin(half) < radius))
    if not len(keep):
        return None
    kind = np.concatenate([np.asarray(boxes.kind, int), np.full(m, LAMP)])[keep]
    base = np.concatenate([np.asarray(boxes.color, float).reshape(-1, 3), LAMP_POST[None].repeat(m, 0)])[keep]
    yaw = np.concatenate([np.asarray(boxes.yaw, float), np.zeros(m)])[keep] - pose[2]
    ego, size, h, n = rel[keep] + cam_xy, size[keep], size[keep, 2], len(keep)
    along = pair(np.cos(yaw), np.sin(yaw))
    across = along[:, ::-1] * (-1, 1)
    local = CORNERS * size[:, None, :2]
    foot = ego[:, None] + local[..., :1] * along[:, None] + local[..., 1:] * across[:, None]
    pts = np.zeros((n, 8, 3))
    pts[:, :4, :2] = pts[:, 4:, :2] = foot
    body = np.where((kind == VEHICLE) & (h <= CAR_HEIGHT), 0.5 * h, h)  # cars: cabin drawn later
    pts[:, 4:, 2] = body[:, None]
    corners = view.cam(pts)
    normal = np.stack([across, -along, -across, along], 1)
    mid = (foot + foot[:, NEXT]) / 2
    visible = np.ones((n, 5), bool)
    visible[:, :4] = ((cam_xy - mid) * normal).sum(-1) > 0
    visible[:, 4] = body < cam.mount_height
    sun = np.array([np.cos(SUN_AZIMUTH - pose[2]), np.sin(SUN_AZIMUTH - pose[2])])
    shade = np.ones((n, 5, 1))
    shade[:, :4, 0] -= 0.5 * light.contrast * (1 - normal @ sun)
    centre = np.concatenate([mid, ego[:, None]], 1)
    lit = light.sun * shade
    if light.headlights > 0:
        head = headlight_gain(centre[..., 0], centre[..., 1])[..., None]
        lit = lit + light.headlights * head * HEAD_RGB
    if pool_at is not None:
        lamps = pool_at(to_world(pose, centre))[..., None]
        lit = lit + 0.4 * light.street_lights * lamps * LAMP_RGB  # facades catch less than the road
    share = haze(np.hypot(centre[..., 0] - cam_xy[0], centre[..., 1] - cam_xy[1]),
                 light.fog_distance, view.max_distance)
    return Items(kind, foot, h, corners, view.uv(corners), visible,
                 hazed(base[:, None] * lit, share, light.sky_bottom), lit[:, 4], share,
                 to_world(pose, ego), dist[keep])


def draw_order(foot: np.ndarray, dist: np.ndarray, cam_xy: np.ndarray) -> list[int]:
    """Far-to-near order of K footprints (K x 4 x 2, ego frame) seen from cam_xy.

    A pair overlapping in view is ordered by a separating line between the footprints
    (the one on the camera's side is nearer); other pairs and cycles fall back to distance.
    """
    k = len(foot)
    by_dist = np.argsort(-dist, kind="stable")
    rel = foot - cam_xy
    lo, hi = interval(np.arctan2(rel[..., 1], rel[..., 0]))
    wide = hi - lo > np.pi
    lo[wide], hi[wide] = -np.pi, np.pi
    i, j = np.nonzero((lo[:, None] < hi[None]) & (lo[None] < hi[:, None]))
    upper = i < j  # each pair once (faster than np.triu on the matrix)
    i, j = i[upper], j[upper]
    edges = foot[:, [1, 2]] - foot[:, [0, 1]]  # two edge directions per footprint
    axes = np.concatenate([edges[i], edges[j]], 1)  # P x 4 candidate separating axes
    corners = foot.transpose(0, 2, 1)
    (imin, imax), (jmin, jmax) = interval(axes @ corners[i]), interval(axes @ corners[j])
    pc = axes @ cam_xy
    i_first = (((imax < jmin) & (pc <= imax)) | ((jmax < imin) & (pc >= imin))).any(1)
    j_first = (((imax < jmin) & (pc >= jmin)) | ((jmax < imin) & (pc <= jmax))).any(1)
    near = np.concatenate([i[i_first & ~j_first], j[j_first & ~i_first]])
    far = np.concatenate([j[i_first & ~j_first], i[j_first & ~i_first]])
    wrong = dist[near] >= dist[far]  # pairs the distance order may get wrong (ties too)
    if not wrong.any():
        return by_dist.tolist()
    # Only items within the distance span of the wrong pairs need a topological sort: any
    # pair straddling the span is ordered right by distance (else it would be wrong too).
    ends = np.concatenate([dist[near[wrong]], dist[far[wrong]]])
    ordered = dist[by_dist]
    span = (ordered >= ends.min()) & (ordered <= ends.max())
    inside = np.zeros(k, bool)
    inside[by_dist[span]] = True
    both = inside[near] & inside[far]
    sorted_span = _topological(by_dist[span].tolist(), near[both].tolist(), far[both].tolist(),
                               dist.tolist())
    first = int(np.argmax(span))
    return by_dist[:first].tolist() + sorted_span + by_dist[first + span.sum():].tolist()


def _topological(nodes: list[int], near: list[int], far: list[int], dist: list[float]) -> list[int]:
    """Nodes ordered so that far[e] comes before near[e]; ties and cycles go farthest first."""
    waits = dict.fromkeys(nodes, 0)  # how many farther items each still waits for
    after: dict[int, list[int]] = {n: [] for n in nodes}
    for n, f in zip(near, far):
        waits[n] += 1
        after[f].append(n)
    ready = [(-dist[n], n) for n in nodes if not waits[n]]
    heapq.heapify(ready)
    order, done = [], set()
    while len(order) < len(nodes):
        if not ready:  # a cycle: release the farthest item left (nodes run far to near)
            n = next(n for n in nodes if n not in done)
            ready.append((-dist[n], n))
        n = heapq.heappop(ready)[1]
        if n in done:
            continue
        done.add(n)
        order.append(n)
        for m in after[n]:
            waits[m] -= 1
            if waits[m] == 0:
                heapq.heappush(ready, (-dist[m], m))
    return order
