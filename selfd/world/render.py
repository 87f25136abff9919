"""Camera renderer of the embedded world, numpy + OpenCV only, hundreds of frames per second.

Ground: every pixel's ego-frame ground point (Camera.ground_grid) is moved into the world
by the ego pose, looked up in the material raster (cv2.remap, nearest) and coloured by the
city palette with a world-anchored grain texture; the sky is a gradient and haze blends
both toward the horizon colour. Boxes (buildings with windows, vehicles with glass and
lights, trees, poles) and street-light heads are drawn far-to-near (painter's algorithm,
ordered by separating lines between footprints). Night adds the ego's headlight cone,
street-light pools and glowing lights; rain a wet road, reflections, streaks and blur;
the sensor exposure, gamma and noise.
"""
from __future__ import annotations

import heapq
from dataclasses import dataclass

import cv2
import numpy as np

from selfd.errors import SelfdError
from selfd.world.appearance import Appearance, Lighting, Palette
from selfd.world.camera import Camera
from selfd.world.scene import BUILDING, GRASS, MATERIALS, POLE, TREE, VEHICLE, Boxes, GroundMap

LAMP = -1  # item kind of a street-light head (from the `lights` array)
LAMP_HEIGHT = 6.0
NEAR = 0.3  # metres: faces are clipped at this depth
SHIFT = 4  # fixed-point bits of cv2 drawing coordinates
SCALE = float(1 << SHIFT)
L8 = cv2.LINE_8
# Per ground material (scene.MATERIALS order): grain amplitude, wet reflectance.
GRAIN = (0.16, 0.06, 0.07, 0.03, 0.05, 0.03)
REFLECT = (0.0, 0.3, 1.0, 0.8, 0.3, 0.8)
HEAD_RGB = np.array([0.8, 0.77, 0.7])
LAMP_RGB = np.array([1.15, 0.9, 0.6])  # sodium-ish street lights
LAMP_POST, TRUNK = (85, 85, 90), np.array([78.0, 60.0, 44.0])
# Vehicle head lights (2) and tail lights (2): day colour (times the light) and glow.
VEHICLE_DAY = np.array([[215.0, 215, 205]] * 2 + [[150, 25, 25]] * 2)
VEHICLE_GLOW = np.array([[255.0, 250, 230]] * 2 + [[255, 40, 30]] * 2)
TEXEL = 0.1  # metres per grain texel; the 512 px texture tiles every 51.2 m
POOL_RES, POOL_SIGMA = 1.0, 4.5  # street-light pool raster: metres per pixel, pool radius
SUN_AZIMUTH = 0.9  # world direction the sun shines from (faces toward it are brighter)
FLOOR, WIN_PITCH, WIN_W, WIN_H = 3.2, 2.6, 1.4, 1.6  # building window grid, metres
# Box faces as corner indices: corners 0-3 at the ground (local +x+y, -x+y, -x-y, +x-y),
# 4-7 above them; side face k joins corners k and k+1, its outward normal is yaw + (k+1) 90 deg.
FACES = np.array([[0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7], [4, 5, 6, 7]])
CORNERS = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) / 2
NEXT = [1, 2, 3, 0]  # the corner after each
# Vehicles up to CAR_HEIGHT are a body (lower half) with a glass cabin on top; taller ones
# are a box with a glass band. Footprints in the vehicle's (length, width) units.
CAR_HEIGHT = 2.2
CABIN = np.array([[0.2, 0.42], [-0.4, 0.42], [-0.4, -0.42], [0.2, -0.42]])
BAND = CORNERS


class RenderError(SelfdError):
    """Bad ground raster or scene handed to the renderer."""


def headlight_gain(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Ego headlights' illumination 0..1 of ego-frame ground points: a cone ahead, fading."""
    dx = np.asarray(x, float) - 2.0  # from the front bumper
    d = np.hypot(dx, y)
    angle = np.arctan2(np.abs(y), np.maximum(dx, 0.1))
    beam = np.exp(-(angle / 0.24) ** 2) * (dx > 0) * np.minimum(d / 3, 1) / (1 + (d / 16) ** 2)
    return np.minimum(1.3 * beam + 0.06 * np.exp(-d / 5) * (dx > -1), 1).astype(np.float32)


def _haze(dist: np.ndarray, fog_distance: float, max_distance: float) -> np.ndarray:
    """Share of haze: exponential fog, forced to 1 toward the culling distance."""
    fade = np.minimum(np.maximum((dist - 0.75 * max_distance) / (0.25 * max_distance), 0), 1)
    return np.maximum(1 - np.exp(-dist / fog_distance), fade * fade * (3 - 2 * fade))


def _to_ego(pose: tuple[float, float, float], xy: np.ndarray) -> np.ndarray:
    c, s = np.cos(pose[2]), np.sin(pose[2])
    d = np.asarray(xy, float) - pose[:2]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


def _to_world(pose: tuple[float, float, float], xy: np.ndarray) -> np.ndarray:
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return np.stack([pose[0] + c * xy[..., 0] - s * xy[..., 1],
                     pose[1] + s * xy[..., 0] + c * xy[..., 1]], -1)


def _clip_near(quads: np.ndarray) -> list[np.ndarray]:
    """Clip convex quads in camera coordinates (N x 4 x 3, depth first) to depth >= NEAR."""
    a, b = quads, quads[:, NEXT]
    keep_a, keep_b = a[..., 0] >= NEAR, b[..., 0] >= NEAR
    with np.errstate(divide="ignore", invalid="ignore"):  # edges that don't cross: unused
        cross = a + (b - a) * ((NEAR - a[..., :1]) / (b[..., :1] - a[..., :1]))
    # per edge a -> b: a itself if in front, then the crossing point if the edge crosses
    pts = np.stack([a, cross], 2).reshape(len(quads), 8, 3)
    use = np.stack([keep_a, keep_a != keep_b], 2).reshape(len(quads), 8)
    return [p[u] for p, u in zip(pts, use)]


def _interval(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Min and max over the last axis of length 4 (faster than .min/.max on tiny axes)."""
    a, b, c, d = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    low, high = np.minimum(np.minimum(a, b), np.minimum(c, d)), np.maximum(np.maximum(a, b), np.maximum(c, d))
    return low, high


def draw_order(foot: np.ndarray, dist: np.ndarray, cam_xy: np.ndarray) -> list[int]:
    """Far-to-near order of K footprints (K x 4 x 2, ego frame) seen from cam_xy.

    A pair overlapping in view is ordered by a separating line between the footprints
    (the one on the camera's side is nearer); other pairs and cycles fall back to distance.
    """
    k = len(foot)
    by_dist = np.argsort(-dist, kind="stable")
    rel = foot - cam_xy
    lo, hi = _interval(np.arctan2(rel[..., 1], rel[..., 0]))
    wide = hi - lo > np.pi
    lo[wide], hi[wide] = -np.pi, np.pi
    i, j = np.nonzero(np.triu((lo[:, None] < hi[None]) & (lo[None] < hi[:, None]), 1))
    edges = foot[:, [1, 2]] - foot[:, [0, 1]]  # two edge directions per footprint
    axes = np.concatenate([edges[i], edges[j]], 1)  # P x 4 candidate separating axes
    corners = foot.transpose(0, 2, 1)
    (imin, imax), (jmin, jmax) = _interval(axes @ corners[i]), _interval(axes @ corners[j])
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


def _hazed(color: np.ndarray, haze: np.ndarray, sky: np.ndarray) -> np.ndarray:
    return color + (sky - color) * haze[..., None]


def _columns(xy: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Points above N ground points: xy N x 2, heights N x n -> N x n x 3."""
    return np.concatenate([np.broadcast_to(xy[:, None], z.shape + (2,)), z[..., None]], -1)


def _colors(c: np.ndarray) -> list:
    """Colour array (..., 3) -> nested lists of floats in 0..255, as cv2 drawing wants."""
    return np.minimum(np.maximum(c, 0), 255).tolist()  # np.clip is slow on small arrays


@dataclass
class _Items:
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


def _grain_texture(rng: np.random.Generator, size: int = 512) -> np.ndarray:
    """Tileable 1/f noise (std 1): filtering white noise in Fourier space makes it periodic."""
    f = np.hypot(*np.meshgrid(np.fft.fftfreq(size), np.fft.fftfreq(size))) * size
    tex = np.fft.ifft2(np.fft.fft2(rng.standard_normal((size, size))) / (1 + f) ** 0.6).real
    return np.clip(tex / tex.std(), -3, 3).astype(np.float32)


def _streak_bank(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """2h x 2w raster of slanted rain streaks; a streak's value 1..255 is the rain intensity
    (x 255) from which it shows, so density grows with intensity."""
    bank = np.zeros((2 * h, 2 * w), np.uint8)
    for _ in range(4 * h * w // 60):
        x0, y0 = rng.uniform(0, 2 * w), rng.uniform(0, 2 * h)
        length, slant = rng.uniform(0.05, 0.16) * h, rng.normal(0.25, 0.06)
        p1 = (x0 + length * np.sin(slant), y0 + length * np.cos(slant))
        cv2.line(bank, (int(x0), int(y0)), (int(p1[0]), int(p1[1])), int(rng.integers(1, 256)), 1)
    return bank


class Renderer:
    """Renders one camera's RGB frames of a GroundMap world. Caches hold only geometry and
    per-condition terms, so one renderer serves every time of day, weather and palette."""

    def __init__(self, camera: Camera, ground: GroundMap, max_distance: float = 80.0, seed: int = 0):
        mat = np.asarray(ground.materials)
        if mat.ndim != 2 or mat.dtype != np.uint8 or not ground.resolution > 0:
            raise RenderError(f"ground map: need a 2-D uint8 material raster and resolution > 0, "
                              f"got {mat.dtype} {mat.shape} at {ground.resolution} m/px")
        self.camera, self.ground, self.max_distance = camera, ground, max_distance
        self._axes_t = np.ascontiguousarray(camera.axes.T)
        grid = camera.ground_grid
        self._sky = np.isnan(grid[..., :1])
        rel = np.nan_to_num(grid) - camera.position[:2]
        flat = np.maximum(np.linalg.norm(rel, axis=-1, keepdims=True), 1e-6)
        rel *= np.minimum(1.0, 1000.0 / flat)  # near-horizon points: keep lookups finite
        gx, gy = (rel + camera.position[:2]).transpose(2, 0, 1)
        self._grid = np.stack([gx, gy], -1).astype(np.float32) / np.float32(ground.resolution)
        dist = np.hypot(np.linalg.norm(rel, axis=-1), camera.mount_height)
        self._dist = np.where(self._sky[..., 0], np.inf, dist)
        self._headlight = np.where(self._sky, 0, headlight_gain(gx, gy)[..., None])
        self._fresnel = (0.3 + 0.7 * (1 - np.exp(-dist / 15)))[..., None]
        self._grain_fade = (np.exp(-dist / 40) / 255).astype(np.float32)
        self._sky_t = (np.clip((np.arange(camera.height) + 1.0) / max(camera.horizon_row + 1, 1.0), 0, 1)
                       ** 0.8)[:, None, None]
        self._amp_lut = np.zeros(256, np.uint8)
        self._amp_lut[:len(GRAIN)] = np.round(np.array(GRAIN) * 255)
        self._refl_lut = np.zeros(256, np.uint8)
        self._refl_lut[:len(REFLECT)] = np.round(np.array(REFLECT) * 255)
        rng = np.random.default_rng(seed)
        self._grain = _grain_texture(rng)
        self._noise = rng.standard_normal((2 * camera.height, 2 * camera.width, 3), dtype=np.float32)
        self._streaks = _streak_bank(rng, camera.height, camera.width)
        self._luts: dict[Palette, np.ndarray] = {}
        self._terms: dict[tuple, tuple] = {}
        self._pools: dict[bytes, np.ndarray] = {}

    def render(self, pose: tuple[float, float, float], boxes: Boxes, lights: np.ndarray,
               appearance: Appearance, rng: np.random.Generator) -> np.ndarray:
        """Frame (uint8 H x W x 3 RGB) seen from ego pose (x, y, yaw) among boxes and street
        lights (M x 2 world positions); rng draws the rain and sensor noise. Leave the ego's
        own box out of `boxes`; Boxes.color is each box's base colour (see paint_boxes)."""
        lights = np.asarray(lights, np.float64)
        if np.shape(pose) != (3,) or (lights.size and (lights.ndim != 2 or lights.shape[1] != 2)):
            raise RenderError(f"render: need pose (x, y, yaw) and lights M x 2, got pose {pose!r} "
                              f"and lights of shape {lights.shape}")
        pose, lights = tuple(float(p) for p in pose), lights.reshape(-1, 2)
        light = appearance.lighting
        pool = self._pool_map(lights) if light.street_lights > 0 and len(lights) else None
        img = self._ground(pose, appearance, light, pool)
        items = self._items(pose, boxes, lights, light, pool)
        if items is not None:  # parts: (item, cv2 drawing function, its arguments after img)
            parts: list[tuple] = []
            for build in (self._face_parts, self._window_parts, self._vehicle_parts,
                          self._tree_parts, self._pole_parts):
                build(items, light, parts)
            rank = [0] * len(items.kind)
            for r, k in enumerate(draw_order(items.foot, items.dist, self.camera.position[:2])):
                rank[k] = r
            parts.sort(key=lambda part: rank[part[0]])  # stable: an item's faces come first
            for _, draw, args in parts:
                draw(img, *args)
        return self._sensor(img, appearance, light, rng)

    # ----- ground and sky -----
    def _lut(self, palette: Palette) -> np.ndarray:
        """Palette colour per material id as a cv2.LUT table (unknown ids: grass)."""
        if palette not in self._luts:
            lut = np.tile(np.uint8(palette.ground[GRASS]), (256, 1))
            lut[:len(MATERIALS)] = palette.ground
            self._luts = {**(self._luts if len(self._luts) < 32 else {}), palette: lut[:, None]}
        return self._luts[palette]

    def _ground_terms(self, app: Appearance, light: Lighting) -> tuple:
        """Per-pixel terms of one condition: ground = albedo * grain * (gain + pool * pool_gain),
        wet-darkened and sheened, + offset (haze and sky)."""
        key = (app.palette, app.time_of_day, app.weather)
        if key not in self._terms:
            haze = _haze(self._dist, light.fog_distance, self.max_distance)[..., None]
            keep = 1 - haze
            gain = (light.sun + light.headlights * self._headlight * HEAD_RGB) * keep
            sky = light.sky_top + (light.sky_bottom - light.sky_top) * self._sky_t
            offset = np.where(self._sky, sky, light.sky_bottom * haze)
            terms = (gain, 0.35 * light.street_lights * LAMP_RGB * keep, offset,
                     0.55 * light.wet / 255 * self._fresnel * np.ones(3),
                     0.35 / 255 * light.wet * light.sky_bottom * self._fresnel * keep)
            terms = tuple(np.ascontiguousarray(t, np.float32) for t in terms)
            self._terms = {**(self._terms if len(self._terms) < 16 else {}), key: terms}
        return self._terms[key]

    def _pool_map(self, lights: np.ndarray) -> np.ndarray:
        """Street-light pools (1 under a lamp) on a coarse raster aligned with the ground map."""
        key = lights.tobytes()
        if key not in self._pools:
            h, w = (np.array(self.ground.materials.shape) * self.ground.resolution / POOL_RES).astype(int) + 1
            pool = np.zeros((h, w), np.float32)
            ij = np.round((lights - self.ground.origin) / POOL_RES).astype(int)
            ok = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
            np.add.at(pool, (ij[ok, 1], ij[ok, 0]), 1.0)
            sigma = POOL_SIGMA / POOL_RES
            pool = np.minimum(cv2.GaussianBlur(pool, (0, 0), sigma) * (2 * np.pi * sigma ** 2), 1.5)
            self._pools = {**(self._pools if len(self._pools) < 8 else {}), key: pool}
        return self._pools[key]

    def _pool_at(self, pool: np.ndarray | None, world: np.ndarray) -> np.ndarray:
        """Pool brightness at world points (... x 2); 0 without street lights."""
        if pool is None:
            return np.zeros(world.shape[:-1], np.float32)
        m = ((world - self.ground.origin) / POOL_RES).astype(np.float32).reshape(1, -1, 2)
        out = cv2.remap(pool, m[..., 0], m[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        return out.reshape(world.shape[:-1])

    def _ground(self, pose, app: Appearance, light: Lighting, pool) -> np.ndarray:
        """Ground (lit, wet, hazed) and sky as uint8 H x W x 3."""
        g = self.ground
        c, s = np.cos(pose[2]), np.sin(pose[2])  # ego ground grid (raster px) -> raster px
        to_raster = np.float32([[c, -s, (pose[0] - g.origin[0]) / g.resolution],
                                [s, c, (pose[1] - g.origin[1]) / g.resolution]])
        raster = cv2.transform(self._grid, to_raster)
        tex = cv2.transform(self._grid, to_raster * np.float32(g.resolution / TEXEL))
        tex -= np.floor(tex * np.float32(1 / len(self._grain))) * np.float32(len(self._grain))
        grain = cv2.remap(self._grain, tex, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        mat = cv2.remap(g.materials, raster, None, cv2.INTER_NEAREST,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=GRASS)
        pool_px = None if pool is None else cv2.remap(
            pool, raster * np.float32(g.resolution / POOL_RES), None, cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT)
        gain, pool_gain, offset, wet_dark, wet_sheen = self._ground_terms(app, light)
        grain *= self._grain_fade
        grain *= cv2.LUT(mat, self._amp_lut)
        grain += 1
        col = cv2.LUT(cv2.merge((mat, mat, mat)), self._lut(app.palette)) * cv2.merge((grain, grain, grain))
        col *= gain if pool_px is None else gain + cv2.merge((pool_px, pool_px, pool_px)) * pool_gain
        if light.wet > 0:  # wet road: darker, mirrors the horizon sky more at grazing angles
            refl = cv2.LUT(mat, self._refl_lut)
            refl = cv2.merge((refl, refl, refl))
            col -= col * (refl * wet_dark)
            col += refl * wet_sheen
        col += offset
        return cv2.convertScaleAbs(col)

    # ----- boxes -----
    def _cam(self, pts: np.ndarray) -> np.ndarray:
        """Ego-frame points (..., 3) -> camera coordinates (depth, right, down)."""
        flat = (pts - self.camera.position).reshape(-1, 3)
        return np.dot(flat, self._axes_t).reshape(pts.shape)

    def _uv(self, cam: np.ndarray) -> np.ndarray:
        """Camera coordinates (..., 3) with depth > 0 -> fixed-point pixels int32 (..., 2)."""
        c = self.camera
        with np.errstate(divide="ignore", invalid="ignore"):  # behind-camera points: never drawn
            uv = cam[..., 1:] * (c.fx * SCALE) / cam[..., :1]
            uv += (c.cx * SCALE, c.cy * SCALE)
            np.minimum(np.maximum(uv, -1e6, out=uv), 1e6, out=uv)
            return uv.astype(np.int32, order="C")

    def _items(self, pose, boxes: Boxes, lights: np.ndarray, light: Lighting, pool) -> _Items | None:
        """Boxes and lamps within max_distance and the field of view, with face colours."""
        m, cam, cam_xy = len(lights), self.camera, self.camera.position[:2]
        xy = np.concatenate([np.asarray(boxes.xy, float).reshape(-1, 2), lights])
        size = np.concatenate([np.asarray(boxes.size, float).reshape(-1, 3),
                               np.tile([0.4, 0.4, LAMP_HEIGHT], (m, 1))])
        rel = _to_ego(pose, xy) - cam_xy
        dist = np.hypot(rel[:, 0], rel[:, 1])
        radius = 0.5 * np.hypot(size[:, 0], size[:, 1])
        half = np.radians(cam.fov_deg) / 2 + 0.1  # bounding circles touching the view cone
        keep = np.flatnonzero((dist - radius < self.max_distance) & (rel[:, 0] + radius > NEAR)
                              & (np.abs(rel[:, 1]) * np.cos(half) - rel[:, 0] * np.sin(half) < radius))
        if not len(keep):
            return None
        kind = np.concatenate([np.asarray(boxes.kind, int), np.full(m, LAMP)])[keep]
        base = np.concatenate([np.asarray(boxes.color, float).reshape(-1, 3),
                               np.tile(LAMP_POST, (m, 1))])[keep]
        yaw = np.concatenate([np.asarray(boxes.yaw, float), np.zeros(m)])[keep] - pose[2]
        ego, size, h, n = rel[keep] + cam_xy, size[keep], size[keep, 2], len(keep)
        along = np.stack([np.cos(yaw), np.sin(yaw)], -1)
        across = along[:, ::-1] * (-1, 1)
        local = CORNERS * size[:, None, :2]
        foot = ego[:, None] + local[..., :1] * along[:, None] + local[..., 1:] * across[:, None]
        pts = np.zeros((n, 8, 3))
        pts[:, :4, :2] = pts[:, 4:, :2] = foot
        body = np.where((kind == VEHICLE) & (h <= CAR_HEIGHT), 0.5 * h, h)  # cars: cabin drawn later
        pts[:, 4:, 2] = body[:, None]
        corners = self._cam(pts)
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
        if pool is not None:
            lamps = self._pool_at(pool, _to_world(pose, centre))[..., None]
            lit = lit + 0.4 * light.street_lights * lamps * LAMP_RGB  # facades catch less than the road
        haze = _haze(np.hypot(centre[..., 0] - cam_xy[0], centre[..., 1] - cam_xy[1]),
                     light.fog_distance, self.max_distance)
        return _Items(kind, foot, h, corners, self._uv(corners), visible,
                      _hazed(base[:, None] * lit, haze, light.sky_bottom), lit[:, 4], haze,
                      _to_world(pose, ego), dist[keep])

    def _face_parts(self, it: _Items, light: Lighting, out: list) -> None:
        """Visible faces of buildings, vehicles and unknown kinds; near-plane clipped if needed."""
        box = ~np.isin(it.kind, (TREE, POLE, LAMP))
        clipped = (_interval(it.cam[:, :4, 0])[0] < NEAR) | (_interval(it.cam[:, 4:, 0])[0] < NEAR)
        k, f = np.nonzero(box[:, None] & it.visible)
        cut = clipped[k]
        uv, colors = np.ascontiguousarray(it.uv[k[:, None], FACES[f]]), _colors(it.color[k, f])
        polys = iter(_clip_near(it.cam[k[cut][:, None], FACES[f[cut]]]))
        cut, k = cut.tolist(), k.tolist()
        for n in range(len(k)):
            pts = self._uv(next(polys)) if cut[n] else uv[n]
            if len(pts) >= 3:
                out.append((k[n], cv2.fillConvexPoly, (pts, colors[n], L8, SHIFT)))

    def _window_parts(self, it: _Items, light: Lighting, out: list) -> None:
        """A grid of windows on each visible building face (one band per floor where windows
        would look under 4 px wide); a hashed share of them is lit at dusk and night."""
        k, f = np.nonzero((it.kind == BUILDING)[:, None] & it.visible[:, :4])
        f1 = (f + 1) % 4
        a, along = it.foot[k, f], it.foot[k, f1] - it.foot[k, f]
        length = np.hypot(along[:, 0], along[:, 1])
        span = np.abs(it.uv[k, f, 0] - it.uv[k, f1, 0]) / SCALE  # projected face width, px
        behind = np.minimum(it.cam[k, f, 0], it.cam[k, f1, 0]) < NEAR  # clipped: treat as wide
        band = ~behind & (span * WIN_W / np.maximum(length, 1) < 4)
        pitch = np.where(band, np.maximum(length - 1, 0.1), WIN_PITCH)
        width = np.where(band, pitch, WIN_W)
        cols = ((length - 1) // pitch).astype(int)
        counts = cols * np.maximum((it.height[k] - 1.5) // FLOOR, 0).astype(int)
        if not counts.sum():
            return
        face = np.repeat(np.arange(len(k)), counts)
        q = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        col, row = q % cols[face], q // cols[face]
        s0 = ((length - cols * pitch + pitch - width) / 2)[face] + col * pitch[face]
        z0 = 1.2 + row * FLOOR
        # camera coordinates are affine in (s, z): corner = A + s * U + z * Z
        cam_a = self._cam(np.concatenate([a, np.zeros((len(k), 1))], 1))[face]
        unit = np.concatenate([along / length[:, None], np.zeros((len(k), 1))], 1)
        cam_u = np.dot(unit, self._axes_t)[face]
        z_dir = self._axes_t[2]
        lo, hi = cam_a + s0[:, None] * cam_u, cam_a + (s0 + width[face])[:, None] * cam_u
        bottom, top = z0[:, None] * z_dir, (z0 + WIN_H)[:, None] * z_dir
        cam = np.stack([lo + bottom, hi + bottom, hi + top, lo + top], 1)
        cell = np.round(it.world[k[face]] * 10).astype(np.int64)
        key = (cell[:, 0] * 73856093) ^ (cell[:, 1] * 19349663) ^ (f[face] * 83492791) ^ (row * 5039) ^ col
        lit = (key * 2654435761 >> 9) % 1000 < light.lit_windows * 1000
        sel = np.flatnonzero(_interval(cam[..., 0])[0] >= NEAR)
        group = face[sel] * 2 + lit[sel]
        order = np.argsort(group, kind="stable")
        sel, group = sel[order], group[order]
        uv = self._uv(cam[sel])
        # glass mirrors the sky; lit windows glow warm; both under the face's haze
        wall, haze, sky = it.color[k, f], it.haze[k, f], light.sky_bottom
        glass = 0.25 * (wall - sky * haze[:, None]) + sky * (0.4 + 0.6 * haze[:, None])
        glow = _hazed(np.array([230.0, 180, 110]) * min(1.0, 2.5 * light.lit_windows), haze, sky)
        table = _colors(np.stack([glass, glow], 1).reshape(-1, 3))
        starts = [0] + (np.flatnonzero(group[1:] != group[:-1]) + 1).tolist()
        for s, e, g in zip(starts, starts[1:] + [len(sel)], group[starts].tolist()):
            out.append((k[g // 2], cv2.fillPoly, (uv[s:e], table[g], L8, SHIFT)))

    def _vehicle_parts(self, it: _Items, light: Lighting, out: list) -> None:
        """A glass cabin with a roof on each car's body (a glass band on taller vehicles);
        head and tail lights."""
        v = np.flatnonzero(it.kind == VEHICLE)
        if not len(v):
            return
        foot, h, car = it.foot[v], it.height[v], it.height[v] <= CAR_HEIGHT
        length, width = foot[:, 0] - foot[:, 1], foot[:, 0] - foot[:, 3]  # +x and +y edge vectors
        cabin = np.where(car[:, None, None], CABIN, BAND)
        cab = foot.mean(1)[:, None] + cabin[..., :1] * length[:, None] + cabin[..., 1:] * width[:, None]
        pts = np.zeros((len(v), 8, 3))
        pts[:, :4, :2] = pts[:, 4:, :2] = cab
        pts[:, :4, 2] = (np.where(car, 0.5, 0.55) * h)[:, None]
        pts[:, 4:, 2] = (np.where(car, 1.0, 0.9) * h)[:, None]
        cam = self._cam(pts)
        edge = cab[:, NEXT] - cab
        show = np.zeros((len(v), 5), bool)
        outward = edge[..., ::-1] * (1, -1)  # corners run counter-clockwise
        show[:, :4] = ((self.camera.position[:2] - (cab + cab[:, NEXT]) / 2) * outward).sum(-1) > 0
        show[:, 4] = car & (h < self.camera.mount_height)
        show &= (_interval(cam[..., 0])[0] >= NEAR)[:, None]
        wall, haze, sky = it.color[v], it.haze[v, :, None], light.sky_bottom
        glass = 0.3 * (wall - sky * haze) + sky * (0.12 + 0.88 * haze)
        glass[:, 4] = wall[:, 4]  # the roof
        colors, uv = _colors(glass), np.ascontiguousarray(self._uv(cam)[:, FACES])
        for i, f in zip(*np.nonzero(show)):
            out.append((v[i], cv2.fillConvexPoly, (uv[i, f], colors[i][f], L8, SHIFT)))
        # lamps at 15 % and 85 % of the front edge (corner 3 -> 0) and the rear edge (1 -> 2)
        start, end = foot[:, [3, 3, 1, 1]], foot[:, [0, 0, 2, 2]]
        xy = start + (end - start) * np.array([0.15, 0.85, 0.15, 0.85])[:, None]
        z = np.minimum(0.7 * np.where(car, 0.5, 1.0) * h, 0.85)[:, None] * np.array([0.95, 0.95, 1.05, 1.05])
        self._light_parts(v, np.concatenate([xy, z[..., None]], -1), it.visible[v][:, [3, 3, 1, 1]],
                          VEHICLE_DAY, VEHICLE_GLOW, light.headlights, 0.07, it, light, out)

    def _light_parts(self, idx, pts, show, day, glow, gain, size, it: _Items, light: Lighting,
                     out: list) -> None:
        """Lights of items idx at ego points pts (N x n x 3) as dots of `size` metres, colour
        day (n x 3) * light + glow (n x 3) * gain; a halo at night for big ones, and on a
        wet road a streaky reflection below, drawn first."""
        cam = self._cam(pts)
        ok = show & (cam[..., 0] >= NEAR)
        if not ok.any():
            return
        grow = 1 + (0.8 if size < 0.2 else 0.3) * gain  # lights look bigger when they glow
        radius = (np.maximum(self.camera.fx * size * grow / np.maximum(cam[..., 0], NEAR), 0.6)
                  * SCALE).astype(int).tolist()
        color = _hazed(day * it.light[idx, None] + glow * gain, it.haze[idx, 4, None], light.sky_bottom)
        colors, dim, faint = _colors(color), _colors(0.25 * color), _colors(0.3 * light.wet * gain * color)
        uv = self._uv(cam).tolist()
        halo = size >= 0.2 and light.sun.max() < 0.2
        wet = light.wet * gain > 0
        if wet:  # the reflection runs from below the light to its mirror image
            ground, mirror = (self._uv(self._cam(pts * (1, 1, z))).tolist() for z in (0, -1))
        for i, j in zip(*(n.tolist() for n in np.nonzero(ok))):
            r = radius[i][j]
            if wet:
                out.append((idx[i], cv2.line,
                            (ground[i][j], mirror[i][j], faint[i][j], max(1, r // 32), L8, SHIFT)))
            if halo:
                out.append((idx[i], cv2.circle, (uv[i][j], 2 * r, dim[i][j], -1, L8, SHIFT)))
            out.append((idx[i], cv2.circle, (uv[i][j], r, colors[i][j], -1, L8, SHIFT)))

    def _tree_parts(self, it: _Items, light: Lighting, out: list) -> None:
        """Trunk, crown ellipse and a lighter crown highlight."""
        t = np.flatnonzero(it.kind == TREE)
        if not len(t):
            return
        xy, h = it.foot[t].mean(1), it.height[t]
        r = 0.5 * np.linalg.norm(it.foot[t, 0] - it.foot[t, 2], axis=1) / np.sqrt(2)
        cam = self._cam(_columns(xy, np.stack([0 * h, 0.62 * h], 1)))
        ok = (cam[:, 1, 0] >= NEAR + r) & (cam[:, 0, 0] >= NEAR)
        uv = self._uv(cam)
        scale = self.camera.fx / np.maximum(cam[:, 1, 0], NEAR)
        axes = np.stack([r, 0.4 * h], 1) * scale[:, None] * SCALE
        high = (uv[:, 1] - axes * (0.25, 0.3)).astype(int).tolist()
        thick = np.maximum(1, 0.3 * scale).astype(int).tolist()
        trunk = _colors(_hazed(TRUNK * it.light[t], it.haze[t, 4], light.sky_bottom))
        crown, shine = _colors(it.color[t, 4]), _colors(it.color[t, 4] * 1.18)
        ends, axes_big = uv.tolist(), axes.astype(int).tolist()
        axes_small = (axes * 0.55).astype(int).tolist()
        for i in np.flatnonzero(ok).tolist():
            out.append((t[i], cv2.line, (ends[i][0], ends[i][1], trunk[i], thick[i], L8, SHIFT)))
            out.append((t[i], cv2.ellipse, (ends[i][1], axes_big[i], 0, 0, 360, crown[i], -1, L8, SHIFT)))
            if axes_small[i][0] >= 2 * SCALE:  # a highlight only where it shows
                out.append((t[i], cv2.ellipse, (high[i], axes_small[i], 0, 0, 360, shine[i], -1, L8, SHIFT)))

    def _pole_parts(self, it: _Items, light: Lighting, out: list) -> None:
        """Poles and lamp posts as lines; street-light heads as (glowing) dots."""
        p = np.flatnonzero((it.kind == POLE) | (it.kind == LAMP))
        if not len(p):
            return
        xy = it.foot[p].mean(1)
        width = np.linalg.norm(it.foot[p, 0] - it.foot[p, 1], axis=1)
        ends = self._cam(_columns(xy, np.stack([0 * width, it.height[p]], 1)))
        uv = self._uv(ends).tolist()
        thick = np.maximum(1, np.round(self.camera.fx * width / np.maximum(ends[:, 0, 0], NEAR)))
        thick = thick.astype(int).tolist()
        colors = _colors(it.color[p, 4])
        for i in np.flatnonzero((ends[..., 0] >= NEAR).all(1)).tolist():
            out.append((p[i], cv2.line, (uv[i][0], uv[i][1], colors[i], thick[i], L8, SHIFT)))
        lamp = it.kind[p] == LAMP
        if lamp.any():
            pts = _columns(xy[lamp], it.height[p[lamp], None])
            self._light_parts(p[lamp], pts, np.ones((lamp.sum(), 1), bool), np.array([[70.0, 70, 72]]),
                              255 * LAMP_RGB[None], light.street_lights, 0.3, it, light, out)

    # ----- weather and sensor -----
    def _sensor(self, img: np.ndarray, app: Appearance, light: Lighting,
                rng: np.random.Generator) -> np.ndarray:
        """Rain streaks, blur, exposure and gamma, then Gaussian noise from the noise bank."""
        h, w = img.shape[:2]
        (sy, ny), (sx, nx) = rng.integers(0, h, 2).tolist(), rng.integers(0, w, 2).tolist()
        if app.weather == "rain" and app.rain_intensity > 0:  # streaks: lighter, grey-toned lines
            mask = cv2.inRange(self._streaks[sy:sy + h, sx:sx + w], 1, int(app.rain_intensity * 255))
            tone = float(np.mean(light.sky_bottom)) * 0.36 + 22
            cv2.copyTo(cv2.convertScaleAbs(img, alpha=0.55, beta=tone), mask, img)
        if app.blur > 0.25:
            img = cv2.GaussianBlur(img, (0, 0), app.blur)
        if app.exposure != 1 or app.gamma != 1:
            x = np.arange(256) / 255.0
            img = cv2.LUT(img, np.clip(255 * (x * app.exposure) ** (1 / app.gamma), 0, 255).astype(np.uint8))
        if app.noise_std > 0:
            noise = self._noise[ny:ny + h, nx:nx + w]
            img = cv2.convertScaleAbs(cv2.scaleAdd(noise, float(app.noise_std), img.astype(np.float32)))
        return img
