"""Night carries less information than day (the paper's night error is ~1.5x day's, Table 3):
past the headlights' short reach the road's layout - road against kerb, sidewalk and verge -
sinks into dark haze and sensor noise, and only some roads have working street lights."""
from __future__ import annotations

import numpy as np
import pytest

from selfd.world.appearance import random_appearance
from selfd.world.generate import SplitSpec, setup_scene
from selfd.world.render_items import to_world
from selfd.world.scene import CROSSWALK, MARKING, ROAD, Boxes

BANDS = ((15.0, 30.0), (30.0, 60.0))  # metres ahead: beyond the near road under the headlights


def road_separability(view, step: int, time: str, band: tuple[float, float]) -> float:
    """d' between road and off-road ground pixels `band` metres away in a frame at `time` of
    the scene's ground and street lights (no boxes: they would hide the ground's truth)."""
    rng = np.random.default_rng(step)
    app = random_appearance(rng, {time: 1.0}, {"clear": 1.0}, view.appearance.palette)
    pose = tuple(view.episode.ego[step, :3])
    grey = view.renderer.render(pose, Boxes.empty(), view.town.lights, app, rng).mean(-1)
    ego = view.camera.ground_grid.astype(float)
    dist = np.hypot(ego[..., 0], ego[..., 1])
    inside = (dist >= band[0]) & (dist < band[1])  # the sky (NaN) is outside every band
    road = np.isin(view.town.material_at(to_world(pose, np.nan_to_num(ego))), (ROAD, MARKING, CROSSWALK))
    a, b = grey[inside & road], grey[inside & ~road]
    if min(len(a), len(b)) < 10:  # e.g. inside a wide junction: nothing to tell apart
        return np.nan
    return abs(a.mean() - b.mean()) / np.sqrt((a.var() + b.var()) / 2 + 1e-6)


@pytest.fixture(scope="module")
def views():
    spec = SplitSpec("nuscenes_singapore", "val", 1, (128, 72))
    return [setup_scene(spec, 0)]


@pytest.mark.parametrize("band", BANDS)
def test_night_hides_the_road_layout_beyond_the_headlights(views, band):
    steps = (40, 90, 140, 190)
    score = {time: np.nanmean([road_separability(v, s, time, band) for v in views for s in steps])
             for time in ("day", "night")}
    assert score["night"] < 0.5 * score["day"], score
