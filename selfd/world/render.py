"""Camera renderer of the embedded world, numpy + OpenCV only, hundreds of frames per second.

Ground: every pixel's ego-frame ground point (Camera.ground_grid) is moved into the world
by the ego pose, looked up in the material raster (cv2.remap, nearest) and coloured by the
city palette with a world-anchored grain texture; the sky is a gradient and haze blends
both toward the horizon colour. Boxes (buildings with windows, vehicles with glass and
lights, trees, poles) and street-light heads are culled and lit in render_items and drawn
far-to-near in render_parts. Night adds the ego's headlight cone, street-light pools and
glowing lights, with glare, a short low beam, only some roads lit and the far field sunk in
dark haze; rain a wet road, reflections, streaks and blur; the sensor exposure, gamma
and noise.
"""
from __future__ import annotations

from functools import partial

import cv2
import numpy as np

from selfd.core.camera import Camera
from selfd.errors import SelfdError
from selfd.world.appearance import Appearance, Lighting, Palette
from selfd.world.render_items import (HEAD_RGB, LAMP_HEIGHT, LAMP_RGB, Items, View, cull_items,
                                      draw_order, haze, headlight_gain)
from selfd.world.render_parts import draw_items
from selfd.world.scene import GRASS, MATERIALS, Boxes, GroundMap

__all__ = ["LAMP_HEIGHT", "RenderError", "Renderer", "draw_order", "headlight_gain"]

# Per ground material (scene.MATERIALS order): grain amplitude, wet reflectance.
GRAIN = (0.16, 0.06, 0.07, 0.03, 0.05, 0.03)
REFLECT = (0.0, 0.3, 1.0, 0.8, 0.3, 0.8)
TEXEL = 0.1  # metres per grain texel; the 512 px texture tiles every 51.2 m
POOL_RES, POOL_SIGMA = 1.0, 4.5  # street-light pool raster: metres per pixel, pool radius
LAMP_CELL = 60.0  # metres: street lights work or not by stretch of road (cells of this size)


class RenderError(SelfdError):
    """Bad ground raster or scene handed to the renderer."""


def working_lights(lights: np.ndarray, share: float) -> np.ndarray:
    """The street lights that work: those in a `share` of LAMP_CELL cells, chosen by a hash of
    the cell, so the same stretches stay dark in every frame and scene of a town."""
    cell = np.floor(lights / LAMP_CELL)
    u = (np.sin(cell @ np.array([12.9898, 78.233])) * 43758.5453) % 1.0
    return lights[u < share]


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
        self._view = View(camera, max_distance)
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
        self._working: dict[tuple, np.ndarray] = {}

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
        lights = self._working_lights(lights, light.lamp_share)
        pool = self._pool_map(lights) if light.street_lights > 0 and len(lights) else None
        img = self._ground(pose, appearance, light, pool)
        items = self._items(pose, boxes, lights, light, pool)
        if items is not None:
            draw_items(img, self._view, items, light)
        return self._sensor(img, appearance, light, rng)

    def _working_lights(self, lights: np.ndarray, share: float) -> np.ndarray:
        """working_lights, cached: a town's lights are the same every frame."""
        key = (lights.tobytes(), share)
        if key not in self._working:
            on = working_lights(lights, share)
            on.flags.writeable = False
            self._working = {**(self._working if len(self._working) < 8 else {}), key: on}
        return self._working[key]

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
            share = haze(self._dist, light.fog_distance, self.max_distance)[..., None]
            keep = 1 - share
            gain = (light.sun + light.headlights * self._headlight * HEAD_RGB) * keep
            sky = light.sky_top + (light.sky_bottom - light.sky_top) * self._sky_t
            offset = np.where(self._sky, sky, light.sky_bottom * share)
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

    def _pool_at(self, pool: np.ndarray, world: np.ndarray) -> np.ndarray:
        """Pool brightness at world points (... x 2)."""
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
        tiles = tex * np.float32(1 / len(self._grain))  # wrap into the texture's first tile
        tex -= np.floor(tiles, out=tiles) * np.float32(len(self._grain))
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
    def _items(self, pose, boxes: Boxes, lights: np.ndarray, light: Lighting, pool) -> Items | None:
        """Boxes and lamps in view, lit (pool: the street-light pool raster or None)."""
        return cull_items(self._view, pose, boxes, lights, light,
                          None if pool is None else partial(self._pool_at, pool))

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
        if light.glare > 0:  # halos around lamps and head lights veil what lies near them
            halo = cv2.GaussianBlur(cv2.subtract(img, (150, 150, 150, 0)), (0, 0), max(1.0, w / 40))
            img = cv2.addWeighted(img, 1.0, halo, 2.0 * light.glare, 0.0)
        if app.blur > 0.25:
            img = cv2.GaussianBlur(img, (0, 0), app.blur)
        if app.exposure != 1 or app.gamma != 1:
            x = np.arange(256) / 255.0
            img = cv2.LUT(img, np.clip(255 * (x * app.exposure) ** (1 / app.gamma), 0, 255).astype(np.uint8))
        if app.noise_std > 0:
            noise = self._noise[ny:ny + h, nx:nx + w]
            img = cv2.convertScaleAbs(cv2.scaleAdd(noise, float(app.noise_std), img.astype(np.float32)))
        return img
