import numpy as np
import pytest

from selfd.errors import SelfdError
from selfd.world.routes import DS, LaneGraph, Path, command_for_turn, nearest_samples, path_geometry
from selfd.world.scene import BUILDING, CROSSWALK, GRASS, KERB, MARKING, POLE, ROAD, SIDEWALK, VEHICLE
from selfd.data.schema import FORWARD, LEFT, RIGHT
from selfd.world.town import TownConfig, make_town


@pytest.fixture(scope="module")
def grid():
    return make_town(TownConfig(seed=7, blocks=(3, 3)))


def _box_frame(boxes):
    t = np.stack([np.cos(boxes.yaw), np.sin(boxes.yaw)], -1)
    return t, np.stack([-t[:, 1], t[:, 0]], -1)


def test_seed_fixes_the_town():
    a, b = (make_town(TownConfig(seed=3, style="irregular", blocks=(3, 3))) for _ in range(2))
    c = make_town(TownConfig(seed=4, style="irregular", blocks=(3, 3)))
    assert np.array_equal(a.ground.materials, b.ground.materials)
    for f in ("xy", "yaw", "size", "kind", "color"):
        assert np.array_equal(getattr(a.boxes, f), getattr(b.boxes, f))
    assert a.ground.materials.shape != c.ground.materials.shape or \
        not np.array_equal(a.ground.materials, c.ground.materials)
    assert not np.array_equal(a.graph.nodes, c.graph.nodes)


def test_network_connected_with_t_and_cross_junctions():
    for seed in range(4):
        town = make_town(TownConfig(seed=seed, style="irregular"))
        deg = town.graph.degree()
        assert town.graph.is_connected()
        assert deg.min() >= 2  # no dead ends: routes never need a U-turn
        assert (deg == 3).any() and (deg == 4).any()
    grid = make_town(TownConfig(seed=0, style="grid", blocks=(3, 3)))
    assert np.sum(grid.graph.degree() == 4) == 4  # every interior node of a 4 x 4 node grid


def test_irregular_has_curved_roads():
    town = make_town(TownConfig(seed=1, style="irregular", curve_fraction=0.3))
    def bend(p):  # largest distance of a centre line from its chord
        c, d = p[-1] - p[0], p - p[0]
        return np.abs(c[0] * d[:, 1] - c[1] * d[:, 0]).max() / np.linalg.norm(c)

    bends = [bend(p) for p in town.graph.polylines]
    assert max(bends) > 3.0 and min(bends) < 1e-6


def test_ground_materials(grid):
    mat, cfg = grid.ground.materials, grid.config
    for m in (GRASS, SIDEWALK, ROAD, MARKING, KERB, CROSSWALK):
        assert (mat == m).any()
    assert (grid.material_at(grid.graph.nodes) == ROAD).all()
    # walking out from a road centre: road, then kerb/sidewalk, then grass
    poly = grid.graph.polylines[0]
    mid, d = poly[len(poly) // 2], poly[len(poly) // 2 + 1] - poly[len(poly) // 2]
    n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    hw = cfg.half_width
    assert grid.material_at(mid + n * (hw - 1.0)) == ROAD
    assert grid.material_at(mid + n * (hw + cfg.sidewalk_width / 2)) == SIDEWALK
    assert grid.material_at(mid + n * (hw + cfg.sidewalk_width + 1.0)) == GRASS
    assert grid.material_at(np.array([1e5, 1e5])) == GRASS


def test_static_objects_stand_where_they_belong(grid):
    boxes = grid.boxes
    kinds = np.bincount(boxes.kind, minlength=4)
    assert kinds.min() > 0
    t, n = _box_frame(boxes)
    half = boxes.size[:, :2, None] / 2
    corners = boxes.xy[:, None] + np.stack([t * half[:, 0] * a + n * half[:, 1] * b
                                            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))], 1)
    building = boxes.kind == BUILDING
    assert (grid.material_at(corners[building]) == GRASS).all()
    parked = boxes.kind == VEHICLE
    assert np.isin(grid.material_at(corners[parked]), (ROAD, MARKING)).all()
    assert np.isin(grid.material_at(boxes.xy[boxes.kind == POLE]), (SIDEWALK, KERB)).all()
    assert np.array_equal(grid.lights, boxes.xy[boxes.kind == POLE])
    assert len(grid.parked) == parked.sum()


@pytest.mark.parametrize("handedness", ["right", "left"])
def test_parked_cars_face_the_traffic_on_their_side(handedness):
    town = make_town(TownConfig(seed=2, blocks=(2, 2), handedness=handedness, parked_density=1.0))
    pts = np.concatenate(town.graph.polylines)
    car = town.parked
    t, n = _box_frame(car)
    nearest = pts[np.argmin(np.linalg.norm(pts[None] - car.xy[:, None], axis=-1), 1)]
    lateral = np.einsum("nk,nk->n", nearest - car.xy, n)  # road centre seen from the car, + = left
    sign = 1 if handedness == "right" else -1  # right-hand: the centre line is on the car's left
    assert len(car) > 10 and (sign * lateral > 3.0).all()


def test_lanes_lie_on_the_handed_side():
    for handedness, sign in (("right", -1), ("left", 1)):
        town = make_town(TownConfig(seed=5, blocks=(2, 2), handedness=handedness))
        lanes = LaneGraph(town)
        for de, lane in enumerate(lanes.lanes):
            assert (len(lane) - 1) * DS > 10.0
            base = town.graph.polylines[de // 2] if de % 2 == 0 else town.graph.polylines[de // 2][::-1]
            d = lane[1] - lane[0]
            left = np.array([-d[1], d[0]]) / np.linalg.norm(d)
            off = (lane[0] - base[np.argmin(np.linalg.norm(base - lane[0], axis=1))]) @ left
            assert off == pytest.approx(sign * town.config.lane_width / 2, abs=0.3)
        for de in range(len(lanes)):
            assert de ^ 1 not in lanes.options(de) and len(lanes.options(de)) >= 1


def test_path_geometry_follows_its_samples_through_extend_and_trim():
    lanes = LaneGraph(make_town(TownConfig(seed=5, blocks=(2, 2))))
    path = Path(lanes, 0, s_start=4.0)

    def check():  # the cached geometry is the one computed afresh from the samples
        for got, want in zip((path.tangent, path.heading, path.curvature), path_geometry(path.xy)):
            assert np.array_equal(got, want)

    check()
    for de in lanes.random_route(np.random.default_rng(0), 4, start=0)[1:]:
        path.extend(de)
        check()
    path.trim(path.s0 + 30.0)
    check()
    # the samples are the route's turns and lanes resampled every DS metres
    step = np.linalg.norm(np.diff(path.xy, axis=0), axis=1)
    assert np.allclose(step, DS, atol=0.05)
    assert np.hypot(*(path.xy[-1] - lanes.lanes[path.edges[-1]][-1])) < DS


def test_nearest_samples_is_path_index_for_many_paths():
    lanes = LaneGraph(make_town(TownConfig(seed=5, blocks=(2, 2))))
    paths = [Path(lanes, de, s_start=3.0 * de) for de in range(6)]
    for p in paths[::2]:
        p.trim(p.s0 + 7.3)
    rng = np.random.default_rng(0)
    s0, count = np.array([p.s0 for p in paths]), np.array([len(p.xy) for p in paths])
    for _ in range(200):  # inside, beyond both ends, and exactly half-way between samples
        s = s0 + rng.choice([rng.uniform(-5, 80), DS * (rng.integers(-3, 200) + 0.5)], len(paths))
        assert nearest_samples(s0, count, s) == [p.index(x) for p, x in zip(paths, s.tolist())]


def test_turn_labels():
    assert command_for_turn(np.radians(10)) == FORWARD
    assert command_for_turn(np.radians(-25)) == FORWARD
    assert command_for_turn(np.radians(90)) == LEFT
    assert command_for_turn(np.radians(-80)) == RIGHT
    assert command_for_turn(np.radians(270)) == RIGHT  # wraps to -90


@pytest.mark.parametrize("bad", [dict(style="spiral"), dict(handedness="middle"), dict(blocks=(0, 2)),
                                 dict(block_size=(10.0, 20.0)), dict(resolution=0.0)])
def test_bad_config_names_the_problem(bad):
    with pytest.raises(SelfdError, match="TownConfig"):
        make_town(TownConfig(**bad))
