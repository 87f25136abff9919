"""Drawing of culled upright boxes (render_items.Items): building faces with window grids,
vehicles with glass and lights, trees, poles and street-light heads. Each builder appends
parts (item, cv2 drawing function, its arguments after the image); draw_items paints them
item by item in draw order (painter's algorithm).
"""
from __future__ import annotations

import cv2
import numpy as np

from selfd.world.appearance import Lighting
from selfd.world.render_items import (CAR_HEIGHT, CORNERS, LAMP, LAMP_RGB, NEAR, NEXT, SCALE, SHIFT,
                                      Items, View, draw_order, hazed, lowest, pair)
from selfd.world.scene import BUILDING, POLE, TREE, VEHICLE

L8 = cv2.LINE_8
TRUNK = np.array([78.0, 60.0, 44.0])
# Vehicle head lights (2) and tail lights (2): day colour (times the light) and glow.
VEHICLE_DAY = np.array([[215.0, 215, 205]] * 2 + [[150, 25, 25]] * 2)
VEHICLE_GLOW = np.array([[255.0, 250, 230]] * 2 + [[255, 40, 30]] * 2)
FLOOR, WIN_PITCH, WIN_W, WIN_H = 3.2, 2.6, 1.4, 1.6  # building window grid, metres
# Box faces as corner indices (render_items.CORNERS order): four sides, then the top.
FACES = np.array([[0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7], [4, 5, 6, 7]])
# Cars' glass cabin and taller vehicles' glass band, in the vehicle's (length, width) units.
CABIN = np.array([[0.2, 0.42], [-0.4, 0.42], [-0.4, -0.42], [0.2, -0.42]])
BAND = CORNERS


def draw_items(img: np.ndarray, view: View, it: Items, light: Lighting) -> None:
    """Paint every item's parts onto img, far to near."""
    parts: list[tuple] = []
    for build in (face_parts, window_parts, vehicle_parts, tree_parts, pole_parts):
        build(view, it, light, parts)
    rank = [0] * len(it.kind)
    for r, k in enumerate(draw_order(it.foot, it.dist, view.camera.position[:2])):
        rank[k] = r
    parts.sort(key=lambda part: rank[part[0]])  # stable: an item's faces come first
    for _, draw, args in parts:
        draw(img, *args)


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


def _columns(xy: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Points above N ground points: xy N x 2, heights N x n -> N x n x 3."""
    out = np.empty(z.shape + (3,))
    out[..., :2], out[..., 2] = xy[:, None], z
    return out


def _colors(c: np.ndarray) -> list:
    """Colour array (..., 3) -> nested lists of floats in 0..255, as cv2 drawing wants."""
    return np.minimum(np.maximum(c, 0), 255).tolist()  # np.clip is slow on small arrays


def face_parts(view: View, it: Items, light: Lighting, out: list) -> None:
    """Visible faces of buildings, vehicles and unknown kinds; near-plane clipped if needed."""
    box = (it.kind != TREE) & (it.kind != POLE) & (it.kind != LAMP)  # np.isin is slow on small arrays
    clipped = (lowest(it.cam[:, :4, 0]) < NEAR) | (lowest(it.cam[:, 4:, 0]) < NEAR)
    k, f = np.nonzero(box[:, None] & it.visible)
    cut = clipped[k]
    uv, colors = np.ascontiguousarray(it.uv[k[:, None], FACES[f]]), _colors(it.color[k, f])
    polys = iter(_clip_near(it.cam[k[cut][:, None], FACES[f[cut]]]) if cut.any() else ())
    quads = [view.uv(next(polys)) if c else q for c, q in zip(cut.tolist(), uv)]
    out.extend((n, cv2.fillConvexPoly, (q, c, L8, SHIFT))
               for n, q, c in zip(k.tolist(), quads, colors) if len(q) >= 3)


def window_parts(view: View, it: Items, light: Lighting, out: list) -> None:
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
    cam_a = view.cam(np.concatenate([a, np.zeros((len(k), 1))], 1))[face]
    unit = np.concatenate([along / length[:, None], np.zeros((len(k), 1))], 1)
    cam_u = np.dot(unit, view.axes_t)[face]
    z_dir = view.axes_t[2]
    lo, hi = cam_a + s0[:, None] * cam_u, cam_a + (s0 + width[face])[:, None] * cam_u
    bottom, top = z0[:, None] * z_dir, (z0 + WIN_H)[:, None] * z_dir
    cam = np.empty((len(face), 4, 3))  # the window's corners (np.stack is slower)
    cam[:, 0], cam[:, 1], cam[:, 2], cam[:, 3] = lo + bottom, hi + bottom, hi + top, lo + top
    cell = np.round(it.world[k[face]] * 10).astype(np.int64)
    key = (cell[:, 0] * 73856093) ^ (cell[:, 1] * 19349663) ^ (f[face] * 83492791) ^ (row * 5039) ^ col
    lit = (key * 2654435761 >> 9) % 1000 < light.lit_windows * 1000
    sel = np.flatnonzero(lowest(cam[..., 0]) >= NEAR)
    group = face[sel] * 2 + lit[sel]
    order = np.argsort(group, kind="stable")
    sel, group = sel[order], group[order]
    uv = view.uv(cam[sel])
    # glass mirrors the sky; lit windows glow warm; both under the face's haze
    wall, haze, sky = it.color[k, f], it.haze[k, f], light.sky_bottom
    glass = 0.25 * (wall - sky * haze[:, None]) + sky * (0.4 + 0.6 * haze[:, None])
    glow = hazed(np.array([230.0, 180, 110]) * min(1.0, 2.5 * light.lit_windows), haze, sky)
    table = _colors(np.stack([glass, glow], 1).reshape(-1, 3))
    starts = [0] + (np.flatnonzero(group[1:] != group[:-1]) + 1).tolist()
    for s, e, g in zip(starts, starts[1:] + [len(sel)], group[starts].tolist()):
        out.append((k[g // 2], cv2.fillPoly, (uv[s:e], table[g], L8, SHIFT)))


def vehicle_parts(view: View, it: Items, light: Lighting, out: list) -> None:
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
    cam = view.cam(pts)
    edge = cab[:, NEXT] - cab
    show = np.zeros((len(v), 5), bool)
    outward = edge[..., ::-1] * (1, -1)  # corners run counter-clockwise
    show[:, :4] = ((view.camera.position[:2] - (cab + cab[:, NEXT]) / 2) * outward).sum(-1) > 0
    show[:, 4] = car & (h < view.camera.mount_height)
    show &= (lowest(cam[..., 0]) >= NEAR)[:, None]
    wall, haze, sky = it.color[v], it.haze[v, :, None], light.sky_bottom
    glass = 0.3 * (wall - sky * haze) + sky * (0.12 + 0.88 * haze)
    glass[:, 4] = wall[:, 4]  # the roof
    colors, uv = _colors(glass), np.ascontiguousarray(view.uv(cam)[:, FACES])
    out.extend((v[i], cv2.fillConvexPoly, (uv[i, f], colors[i][f], L8, SHIFT))
               for i, f in zip(*(n.tolist() for n in np.nonzero(show))))
    # lamps at 15 % and 85 % of the front edge (corner 3 -> 0) and the rear edge (1 -> 2)
    start, end = foot[:, [3, 3, 1, 1]], foot[:, [0, 0, 2, 2]]
    xy = start + (end - start) * np.array([0.15, 0.85, 0.15, 0.85])[:, None]
    z = np.minimum(0.7 * np.where(car, 0.5, 1.0) * h, 0.85)[:, None] * np.array([0.95, 0.95, 1.05, 1.05])
    _light_parts(view, it, light, out, v, np.concatenate([xy, z[..., None]], -1),
                 it.visible[v][:, [3, 3, 1, 1]], VEHICLE_DAY, VEHICLE_GLOW, light.headlights, 0.07)


def _light_parts(view: View, it: Items, light: Lighting, out: list, idx, pts, show, day, glow,
                 gain, size) -> None:
    """Lights of items idx at ego points pts (N x n x 3) as dots of `size` metres, colour
    day (n x 3) * light + glow (n x 3) * gain; a halo at night for big ones, and on a
    wet road a streaky reflection below, drawn first."""
    cam = view.cam(pts)
    ok = show & (cam[..., 0] >= NEAR)
    if not ok.any():
        return
    grow = 1 + (0.8 if size < 0.2 else 0.3) * gain  # lights look bigger when they glow
    radius = (np.maximum(view.camera.fx * size * grow / np.maximum(cam[..., 0], NEAR), 0.6)
              * SCALE).astype(int).tolist()
    color = hazed(day * it.light[idx, None] + glow * gain, it.haze[idx, 4, None], light.sky_bottom)
    colors, uv = _colors(color), view.uv(cam).tolist()
    halo = size >= 0.2 and light.sun.max() < 0.2
    wet = light.wet * gain > 0
    if halo:
        dim = _colors(0.25 * color)
    if wet:  # the reflection runs from below the light to its mirror image
        faint = _colors(0.3 * light.wet * gain * color)
        ground, mirror = (view.uv(view.cam(pts * (1, 1, z))).tolist() for z in (0, -1))
    for i, j in zip(*(n.tolist() for n in np.nonzero(ok))):
        r = radius[i][j]
        if wet:
            out.append((idx[i], cv2.line,
                        (ground[i][j], mirror[i][j], faint[i][j], max(1, r // 32), L8, SHIFT)))
        if halo:
            out.append((idx[i], cv2.circle, (uv[i][j], 2 * r, dim[i][j], -1, L8, SHIFT)))
        out.append((idx[i], cv2.circle, (uv[i][j], r, colors[i][j], -1, L8, SHIFT)))


def tree_parts(view: View, it: Items, light: Lighting, out: list) -> None:
    """Trunk, crown ellipse and a lighter crown highlight."""
    t = np.flatnonzero(it.kind == TREE)
    if not len(t):
        return
    xy, h = it.foot[t].mean(1), it.height[t]
    r = 0.5 * np.linalg.norm(it.foot[t, 0] - it.foot[t, 2], axis=1) / np.sqrt(2)
    cam = view.cam(_columns(xy, pair(0 * h, 0.62 * h)))
    ok = (cam[:, 1, 0] >= NEAR + r) & (cam[:, 0, 0] >= NEAR)
    uv = view.uv(cam)
    scale = view.camera.fx / np.maximum(cam[:, 1, 0], NEAR)
    axes = pair(r, 0.4 * h) * scale[:, None] * SCALE
    high = (uv[:, 1] - axes * (0.25, 0.3)).astype(int).tolist()
    thick = np.maximum(1, 0.3 * scale).astype(int).tolist()
    trunk = _colors(hazed(TRUNK * it.light[t], it.haze[t, 4], light.sky_bottom))
    crown, shine = _colors(it.color[t, 4]), _colors(it.color[t, 4] * 1.18)
    ends, axes_big = uv.tolist(), axes.astype(int).tolist()
    axes_small = (axes * 0.55).astype(int).tolist()
    for i in np.flatnonzero(ok).tolist():
        out.append((t[i], cv2.line, (ends[i][0], ends[i][1], trunk[i], thick[i], L8, SHIFT)))
        out.append((t[i], cv2.ellipse, (ends[i][1], axes_big[i], 0, 0, 360, crown[i], -1, L8, SHIFT)))
        if axes_small[i][0] >= 2 * SCALE:  # a highlight only where it shows
            out.append((t[i], cv2.ellipse, (high[i], axes_small[i], 0, 0, 360, shine[i], -1, L8, SHIFT)))


def pole_parts(view: View, it: Items, light: Lighting, out: list) -> None:
    """Poles and lamp posts as lines; street-light heads as (glowing) dots."""
    p = np.flatnonzero((it.kind == POLE) | (it.kind == LAMP))
    if not len(p):
        return
    xy = it.foot[p].mean(1)
    width = np.linalg.norm(it.foot[p, 0] - it.foot[p, 1], axis=1)
    ends = view.cam(_columns(xy, pair(0 * width, it.height[p])))
    uv = view.uv(ends).tolist()
    thick = np.maximum(1, np.round(view.camera.fx * width / np.maximum(ends[:, 0, 0], NEAR)))
    thick = thick.astype(int).tolist()
    colors = _colors(it.color[p, 4])
    for i in np.flatnonzero((ends[..., 0] >= NEAR).all(1)).tolist():
        out.append((p[i], cv2.line, (uv[i][0], uv[i][1], colors[i], thick[i], L8, SHIFT)))
    lamp = it.kind[p] == LAMP
    if lamp.any():
        pts = _columns(xy[lamp], it.height[p[lamp], None])
        _light_parts(view, it, light, out, p[lamp], pts, np.ones((lamp.sum(), 1), bool),
                     np.array([[70.0, 70, 72]]), 255 * LAMP_RGB[None], light.street_lights, 0.3)
