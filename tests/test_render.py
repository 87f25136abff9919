"""Renderer behaviour on a tiny synthetic street (no town generator needed).

`python tests/test_render.py [out_dir]` also writes day/dusk/night/rain PNGs of the street
and prints frames per second (one core) for day/clear and night/rain.
"""
from __future__ import annotations

import sys
import time
from dataclasses import replace

import cv2
import numpy as np
import pytest

from selfd.core.camera import Camera
from selfd.world.appearance import (Appearance, AppearanceError, box_colors, get_palette,
                                    paint_boxes, random_appearance)
from selfd.world.render import Renderer, RenderError, draw_order, headlight_gain, working_lights
from selfd.world.scene import (BUILDING, CROSSWALK, KERB, MARKING, POLE, ROAD, SIDEWALK, TREE,
                               VEHICLE, Boxes, GroundMap)

CAM = Camera(200, 112)
RES, SIDE = 0.25, 2000  # 500 m square town raster
ROAD_Y, HALF = 250.0, 5.0  # road along +x at y = 250, two 5 m lanes
EGO = (150.0, 247.5, 0.0)  # right lane, heading east
PALETTE = get_palette("boston")


def _fill(mat: np.ndarray, x0, x1, y0, y1, value) -> None:
    """Paint world rectangle [x0, x1) x [y0, y1) metres."""
    mat[int(y0 / RES):int(y1 / RES), int(x0 / RES):int(x1 / RES)] = value


def street_ground() -> GroundMap:
    """East-west road with edge and dashed centre lines, kerbs, sidewalks, a crossing at x = 300."""
    mat = np.zeros((SIDE, SIDE), np.uint8)
    for cx, cy, horizontal in ((0, ROAD_Y, True), (300.0, 0, False)):
        def band(a, b, v, cx=cx, cy=cy, horizontal=horizontal):
            if horizontal:
                _fill(mat, 0, 500, cy + a, cy + b, v)
            else:
                _fill(mat, cx + a, cx + b, 0, 500, v)
        band(-HALF - 3.5, HALF + 3.5, SIDEWALK)
        band(-HALF - 0.3, HALF + 0.3, KERB)
        band(-HALF, HALF, ROAD)
    _fill(mat, 0, 500, ROAD_Y - HALF + 0.2, ROAD_Y - HALF + 0.35, MARKING)
    _fill(mat, 0, 500, ROAD_Y + HALF - 0.35, ROAD_Y + HALF - 0.2, MARKING)
    for x in np.arange(0, 500, 9.0):
        _fill(mat, x, x + 3, ROAD_Y - 0.08, ROAD_Y + 0.08, MARKING)
    _fill(mat, 300 - HALF, 300 + HALF, ROAD_Y - HALF, ROAD_Y + HALF, ROAD)
    for y in np.arange(ROAD_Y - HALF, ROAD_Y + HALF, 1.0):
        _fill(mat, 292.0, 294.5, y, y + 0.5, CROSSWALK)
    return GroundMap(mat, (0.0, 0.0), RES)


def street_boxes(seed: int = 0) -> tuple[Boxes, np.ndarray]:
    """Buildings, trees, poles and parked cars on both sides; a few moving cars; street lights."""
    rng = np.random.default_rng(seed)
    rows = []  # (x, y, yaw, length, width, height, kind)
    for side in (-1, 1):
        for x in np.arange(100, 460, 13.0):
            if abs(x - 300) > 14:
                rows.append((x, ROAD_Y + side * (HALF + 3.5 + 7), 0, 11.5, 12, rng.uniform(8, 30), BUILDING))
        for x in np.arange(104, 460, 9.0):
            rows.append((x, ROAD_Y + side * (HALF + 2.2), 0, 3, 3, rng.uniform(5, 8), TREE))
        for x in np.arange(110, 460, 16.0):
            rows.append((x + 5, ROAD_Y + side * (HALF + 1.0), 0, 0.25, 0.25, 4.0, POLE))
        for x in np.arange(120, 460, 15.0):
            if rng.random() < 0.9:
                rows.append((x, ROAD_Y + side * (HALF - 1.1), 0, 4.5, 1.9, 1.5, VEHICLE))
    for x, lane, yaw in ((175, -2.5, 0), (215, -2.5, 0), (238, -2.5, 0), (190, 2.5, np.pi),
                         (207, 2.5, np.pi), (250, 2.5, np.pi), (300, 20, np.pi / 2)):
        rows.append((x if lane != 20 else 301.5, ROAD_Y + lane if lane != 20 else ROAD_Y - 25, yaw,
                     4.6, 1.9, 1.5, VEHICLE))
    a = np.array(rows, float)
    kind = a[:, 6].astype(np.int8)
    boxes = Boxes(a[:, :2].astype(np.float32), a[:, 2].astype(np.float32), a[:, 3:6].astype(np.float32),
                  kind, box_colors(PALETTE, kind, rng))
    lights = np.array([(x, ROAD_Y + s * (HALF + 0.8)) for x in np.arange(105, 460, 25.0) for s in (-1, 1)])
    return boxes, lights


@pytest.fixture(scope="module")
def world():
    ground = street_ground()
    boxes, lights = street_boxes()
    return Renderer(CAM, ground), ground, boxes, lights


def _app(time="day", weather="clear", **kw) -> Appearance:
    return Appearance(PALETTE, time, weather, **{"noise_std": 0.0, "blur": 0.0, **kw})


def _render(renderer, boxes, lights, app, pose=EGO, seed=0):
    return renderer.render(pose, boxes, lights, app, np.random.default_rng(seed))


def _box(xy, size, color, kind=BUILDING, yaw=0.0) -> Boxes:
    return Boxes(np.float32([xy]), np.float32([yaw]), np.float32([size]), np.int8([kind]), np.uint8([color]))


def _ahead(ego_xy, pose=EGO) -> tuple[float, float]:
    """World point at ego-frame (x, y) for the pose."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return pose[0] + c * ego_xy[0] - s * ego_xy[1], pose[1] + s * ego_xy[0] + c * ego_xy[1]


def test_output_is_uint8_rgb_of_camera_size(world):
    renderer, _, boxes, lights = world
    img = _render(renderer, boxes, lights, _app(noise_std=2.0))
    assert img.dtype == np.uint8 and img.shape == (CAM.height, CAM.width, 3)


def test_ground_marking_lands_on_projected_pixel():
    pose = (37.3, 55.1, 0.7)
    mat = np.full((800, 800), ROAD, np.uint8)
    wx, wy = _ahead((10.0, 1.0), pose)
    c, r = int(wx / 0.1), int(wy / 0.1)
    mat[r - 2:r + 3, c - 2:c + 3] = MARKING  # 0.5 m patch
    img = Renderer(CAM, GroundMap(mat, (0.0, 0.0), 0.1)).render(
        pose, Boxes.empty(), np.zeros((0, 2)), _app(), np.random.default_rng(0))
    (u, v), _ = CAM.project(np.array([10.0, 1.0, 0.0]))
    near_ground = np.nan_to_num(CAM.ground_grid[..., 0], nan=1e9) < 30  # not sky or far haze
    grey = img.astype(float).mean(2) * near_ground
    assert grey[int(round(v)), int(round(u))] > 180
    ys, xs = np.nonzero(grey > 180)
    assert abs(xs.mean() - u) < 1.5 and abs(ys.mean() - v) < 1.5


def test_deterministic_for_fixed_seed(world):
    renderer, _, boxes, lights = world
    app = _app("night", "rain", noise_std=3.0, blur=0.6, rain_intensity=0.8)
    a, b = (_render(renderer, boxes, lights, app, seed=5) for _ in range(2))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, _render(renderer, boxes, lights, app, seed=6))
    twin = Renderer(CAM, renderer.ground)  # same default seed: same noise and streak banks
    assert np.array_equal(a, _render(twin, boxes, lights, app, seed=5))


def test_night_is_dark_except_headlights(world):
    renderer, _, boxes, lights = world
    day = _render(renderer, boxes, lights, _app()).astype(float)
    night = _render(renderer, boxes, lights, _app("night")).astype(float)
    assert night.mean() < 0.5 * day.mean()
    grid = CAM.ground_grid
    gain = np.nan_to_num(headlight_gain(grid[..., 0], grid[..., 1]))
    ground = ~np.isnan(grid[..., 0]) & (grid[..., 0] < 60)
    # empty road: no boxes or street lights in the way
    empty = _render(renderer, Boxes.empty(), np.zeros((0, 2)), _app("night")).astype(float).mean(2)
    assert empty[ground & (gain > 0.5)].mean() > 4 * empty[ground & (gain < 0.05)].mean()


def test_street_lights_light_the_ground_at_night(world):
    renderer, _, _, lights = world
    app = _app("night")
    every = replace(app, time_of_day="dusk")  # dusk: more of the street lights work
    assert app.lighting.lamp_share < every.lighting.lamp_share
    lit = _render(renderer, Boxes.empty(), lights, app).astype(float)
    dark = _render(renderer, Boxes.empty(), np.zeros((0, 2)), app).astype(float)
    assert lit.mean() > dark.mean() + 0.3
    many = np.random.default_rng(0).uniform(0, 3000, (4000, 2))
    on = working_lights(many, app.lighting.lamp_share)
    assert abs(len(on) / len(many) - app.lighting.lamp_share) < 0.05  # only some roads are lit ...
    assert np.array_equal(on, working_lights(many, app.lighting.lamp_share))  # ... the same ones
    working = working_lights(lights, app.lighting.lamp_share)
    assert np.array_equal(lit, _render(renderer, Boxes.empty(), working, app))  # the others are off
    for share in (app.lighting.lamp_share, every.lighting.lamp_share):  # the renderer's cache of them
        assert np.array_equal(renderer._working_lights(lights, share), working_lights(lights, share))


def test_rain_streaks_and_wet_road(world):
    renderer, _, boxes, lights = world
    clear = _render(renderer, boxes, lights, _app())
    dry_rain = _render(renderer, boxes, lights, _app("day", "rain", rain_intensity=0.0))
    rain = _render(renderer, boxes, lights, _app("day", "rain", rain_intensity=1.0))
    assert np.abs(rain.astype(int) - clear).mean() > 5
    streak = np.abs(rain.astype(int) - dry_rain).max(2) > 10
    assert 0.01 < streak.mean() < 0.3  # thin lines, not a wash
    assert (rain.astype(int) - dry_rain)[streak].mean() > 0  # streaks are brighter


def test_nearer_box_occludes_farther_in_any_input_order():
    ground = GroundMap(np.full((400, 400), ROAD, np.uint8), (0.0, 0.0), 0.5)
    renderer, pose = Renderer(CAM, ground), (20.0, 100.0, 0.0)
    near = _box(_ahead((10, 0), pose), (1, 2, 2.5), (250, 0, 0), VEHICLE)
    far = _box(_ahead((20, 0), pose), (2, 8, 6), (0, 0, 250))
    (u, v), _ = CAM.project(np.array([9.5, 0.0, 0.6]))
    for boxes in (Boxes.concat([near, far]), Boxes.concat([far, near])):
        img = renderer.render(pose, boxes, np.zeros((0, 2)), _app(), np.random.default_rng(0))
        r, _, b = img[int(v), int(u)].astype(int)
        assert r > 100 and b < 60
        (u2, v2), _ = CAM.project(np.array([19.0, 3.0, 4.0]))
        assert img[int(v2), int(u2), 2] > 100  # the far box shows beside the near one


def test_parked_car_drawn_over_long_building_beside_it():
    """Centre distance would draw the 60 m building last and hide the car; footprints don't."""
    ground = GroundMap(np.full((400, 400), ROAD, np.uint8), (0.0, 0.0), 0.5)
    renderer, pose = Renderer(CAM, ground), (20.0, 100.0, 0.0)
    building = _box(_ahead((33, -12), pose), (60, 10, 20), (0, 0, 250))
    car = _box(_ahead((25, -4.5), pose), (4.5, 1.9, 1.5), (250, 0, 0), VEHICLE)
    img = renderer.render(pose, Boxes.concat([car, building]), np.zeros((0, 2)), _app(),
                          np.random.default_rng(0))
    (u, v), _ = CAM.project(np.array([22.75, -4.5, 0.4]))  # rear face of the car
    r, _, b = img[int(round(v)), int(round(u))].astype(int)
    assert r > 100 and b < 60


def test_draw_order_puts_farther_first():
    sq = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], float)
    foot = np.stack([sq + (30, 0), sq + (10, 0), sq + (20, 0.5)])
    assert draw_order(foot, np.array([30.0, 10, 20]), np.zeros(2)) == [0, 2, 1]


def test_draw_order_resolves_a_chain_the_distances_get_wrong():
    """Building (centre 23.3 m) behind a tree (25.3 m) behind a car (23.9 m), all on the right."""
    def rect(x0, x1, y0, y1):
        return np.array([[x1, y1], [x0, y1], [x0, y0], [x1, y0]], float)
    foot = np.stack([rect(0, 40, -14, -10), rect(22.5, 25.5, -9.5, -6.5), rect(21.25, 25.75, -5.45, -3.55),
                     rect(60, 62, 5, 7)])
    dist = np.linalg.norm(foot.mean(1), axis=1)
    order = draw_order(foot, dist, np.zeros(2))
    assert order.index(0) < order.index(1) < order.index(2) and order[0] == 3


def test_box_behind_camera_is_not_drawn(world):
    renderer = world[0]
    behind = _box(_ahead((-8, 0)), (4, 4, 20), (255, 0, 255))
    with_box = _render(renderer, behind, np.zeros((0, 2)), _app())
    without = _render(renderer, Boxes.empty(), np.zeros((0, 2)), _app())
    assert np.array_equal(with_box, without)


def test_box_straddling_the_camera_is_clipped_not_dropped():
    ground = GroundMap(np.full((400, 400), ROAD, np.uint8), (0.0, 0.0), 0.5)
    renderer, pose = Renderer(CAM, ground), (20.0, 100.0, 0.0)
    wall = _box(_ahead((0, -5), pose), (40, 1, 10), (0, 250, 0))  # from 20 m behind to 20 m ahead
    img = renderer.render(pose, wall, np.zeros((0, 2)), _app(), np.random.default_rng(0))
    assert img[CAM.height // 3, 5:20, 1].mean() > 100 or img[CAM.height // 3, -20:-5, 1].mean() > 100


def test_conditions_change_the_picture(world):
    renderer, _, boxes, lights = world
    frames = {t: _render(renderer, boxes, lights, _app(t)).astype(float) for t in ("day", "dusk", "night")}
    assert frames["day"].mean() > frames["dusk"].mean() > frames["night"].mean()
    cloudy = _render(renderer, boxes, lights, _app("day", "cloudy")).astype(float)
    sky = (slice(0, 10), slice(None))
    assert cloudy[sky].std(2).mean() < frames["day"][sky].std(2).mean()  # grey, not blue


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(RenderError, match="uint8"):
        Renderer(CAM, GroundMap(np.zeros((4, 4)), (0.0, 0.0), 1.0))
    with pytest.raises(AppearanceError, match="weather"):
        Appearance(PALETTE, "day", "snow")
    with pytest.raises(AppearanceError, match="palette"):
        get_palette("atlantis")
    assert get_palette("argoverse").name == "pittsburgh"
    web = get_palette("web", np.random.default_rng(1))
    assert web.name == "web" and web != get_palette("web", np.random.default_rng(2))


def test_bad_pose_or_lights_raise(world):
    renderer = world[0]
    with pytest.raises(RenderError, match="pose"):
        renderer.render((1.0, 2.0), Boxes.empty(), np.zeros((0, 2)), _app(), np.random.default_rng(0))
    with pytest.raises(RenderError, match="lights"):
        renderer.render(EGO, Boxes.empty(), np.zeros((4, 3)), _app(), np.random.default_rng(0))


def test_other_cameras_and_web_conditions_render(world):
    _, ground, boxes, lights = world
    rng = np.random.default_rng(4)
    for cam in (Camera(320, 180, fov_deg=90, lateral_offset=0.4),
                Camera(160, 96, pitch_deg=-2, mount_height=2.0)):
        renderer = Renderer(cam, ground)
        for _ in range(4):
            palette = get_palette("web", rng)
            app = random_appearance(rng, {"day": 1, "dusk": 1, "night": 1},
                                    {"clear": 1, "cloudy": 1, "rain": 1}, palette)
            img = renderer.render(EGO, paint_boxes(boxes, palette, rng), lights, app, rng)
            assert img.shape == (cam.height, cam.width, 3) and img.dtype == np.uint8 and img.std() > 5


def test_exposure_and_noise_act_as_a_sensor(world):
    renderer, _, boxes, lights = world
    base = _render(renderer, boxes, lights, _app()).astype(float)
    bright = _render(renderer, boxes, lights, _app(exposure=1.3)).astype(float)
    noisy = _render(renderer, boxes, lights, _app(noise_std=4.0)).astype(float)
    assert bright.mean() > base.mean() + 10
    assert 2.5 < (noisy - base).std() < 5.5 and abs((noisy - base).mean()) < 1


def test_random_appearance_follows_probabilities():
    rng = np.random.default_rng(0)
    draws = [random_appearance(rng, {"day": 0.74, "night": 0.26}, {"clear": 1.0}, PALETTE)
             for _ in range(400)]
    share = np.mean([a.time_of_day == "night" for a in draws])
    assert 0.18 < share < 0.34 and all(a.weather == "clear" and a.rain_intensity == 0 for a in draws)


def _fps(renderer, boxes, lights, app, n=300) -> float:
    rng = np.random.default_rng(0)
    renderer.render(EGO, boxes, lights, app, rng)
    t = time.process_time()  # CPU time: frames per second of one busy core
    for i in range(n):
        renderer.render((EGO[0] + 0.3 * i, EGO[1], EGO[2]), boxes, lights, app, rng)
    return n / (time.process_time() - t)


if __name__ == "__main__":
    cv2.setNumThreads(1)
    out = sys.argv[1] if len(sys.argv) > 1 else "."
    ground = street_ground()
    boxes, lights = street_boxes()
    renderer = Renderer(CAM, ground)
    ego = renderer._items(EGO, boxes, lights, _app().lighting, None)
    print(f"items in view: {len(ego.kind)} (boxes {int((ego.kind >= 0).sum())})")
    conditions = {"day": _app(noise_std=2.0), "dusk": _app("dusk", noise_std=2.0),
                  "night": _app("night", noise_std=2.0), "rain": _app("day", "rain", noise_std=2.0, blur=0.6),
                  "night_rain": _app("night", "rain", noise_std=2.0, blur=0.6),
                  "cloudy": _app("day", "cloudy", noise_std=2.0)}
    for name, app in conditions.items():
        img = _render(renderer, boxes, lights, app)
        big = cv2.resize(img, (CAM.width * 4, CAM.height * 4), interpolation=cv2.INTER_NEAREST)
        cv2.imwrite(f"{out}/render_{name}.png", cv2.cvtColor(big, cv2.COLOR_RGB2BGR))
    for city in ("singapore", "phoenix", "web"):  # city palettes repaint the same street
        palette = get_palette(city, np.random.default_rng(3))
        painted = paint_boxes(boxes, palette, np.random.default_rng(0))
        img = _render(renderer, painted, lights, Appearance(palette, noise_std=2.0))
        big = cv2.resize(img, (CAM.width * 4, CAM.height * 4), interpolation=cv2.INTER_NEAREST)
        cv2.imwrite(f"{out}/render_{city}.png", cv2.cvtColor(big, cv2.COLOR_RGB2BGR))
    for name in ("day", "night_rain"):
        print(f"{name}: {_fps(renderer, boxes, lights, conditions[name]):.0f} frames/s")
