import numpy as np
import pytest

from selfd.data.schema import EGO_LENGTH, EGO_WIDTH, FORWARD, LEFT, RIGHT
from selfd.errors import SelfdError
from selfd.world.routes import LaneGraph
from selfd.world.scene import CROSSWALK, MARKING, ROAD
from selfd.world.town import TownConfig, make_town
from selfd.world.traffic import MARGIN, DriverProfile, TrafficWorld, _axis_points, boxes_overlap, simulate, step

PROFILE = DriverProfile(cruise=10.0)


@pytest.fixture(scope="module", params=[("grid", "right", 15), ("irregular", "left", 13)])
def run(request):
    style, handedness, seed = request.param
    town = make_town(TownConfig(seed=seed, style=style, handedness=handedness, blocks=(3, 3)))
    return town, simulate(town, PROFILE, 120.0, 8, np.random.default_rng(seed))


def test_bicycle_zero_steer_goes_straight_at_constant_speed():
    s = np.array([1.0, 2.0, 0.3, 5.0])
    for _ in range(50):
        s = step(s, 0.0, 0.0, 0.1, 2.7)
    assert s[3] == pytest.approx(5.0)
    assert s[2] == pytest.approx(0.3)
    assert s[:2] == pytest.approx([1.0 + 25 * np.cos(0.3), 2.0 + 25 * np.sin(0.3)])
    turned = step(np.array([[0, 0, 0, 5.0], [0, 0, 0, 0.0]]), 0.2, -1.0, 0.1, 2.7)
    assert turned[0, 2] > 0 and turned[1, 3] == 0.0  # positive steer turns left; no reversing


def test_boxes_overlap():
    box = np.array([0, 0, 0, 4.0, 2.0])
    others = np.array([[3.9, 0, 0, 4.0, 2.0], [4.1, 0, 0, 4.0, 2.0], [0, 2.1, 0, 4.0, 2.0],
                       [3.0, 3.0, np.pi / 4, 4.0, 2.0], [2.5, 2.5, np.pi / 4, 4.0, 2.0]])
    assert boxes_overlap(box, others).tolist() == [True, False, False, False, True]


def test_episode_arrays(run):
    town, ep = run
    assert ep.t.shape == (1200,) and ep.ego.shape == (1200, 4) and ep.command.dtype == np.int8
    assert ep.others.shape == (1200, 8, 5)
    assert ep.others_color.shape == (8, 3) and ep.others_height.shape == (8,)
    assert np.abs(np.diff(ep.others[:, :, :2], axis=0)).sum() > 1000  # traffic moves


def test_ego_drives_on_its_side_of_the_road(run):
    town, ep = run
    sign = -1 if town.handedness == "right" else 1
    pts = np.concatenate([p[::2] for p in town.graph.polylines])
    offsets = []
    for x, y, yaw, _ in ep.ego[::5]:
        if np.hypot(*(town.graph.nodes - (x, y)).T).min() < 16.0:
            continue  # inside or next to an intersection
        d = np.array([x, y]) - pts[np.argmin(np.hypot(*(pts - (x, y)).T))]
        offsets.append(-np.sin(yaw) * d[0] + np.cos(yaw) * d[1])  # + = left of the heading
    offsets = sign * np.array(offsets)
    assert len(offsets) > 50
    assert np.median(offsets) == pytest.approx(town.config.lane_width / 2, abs=0.2)
    assert (offsets > 0.5).mean() > 0.97


def test_ego_stays_on_the_road(run):
    town, ep = run
    assert np.isin(town.material_at(ep.ego[:, :2]), (ROAD, MARKING, CROSSWALK)).all()


def test_no_collisions(run):
    town, ep = run
    p = town.parked
    parked = np.column_stack([p.xy, p.yaw, p.size[:, :2]])
    for k in range(len(ep.t)):
        box = np.concatenate([ep.ego[k, :3], [EGO_LENGTH, EGO_WIDTH]])
        assert not boxes_overlap(box, np.concatenate([ep.others[k], parked])).any(), f"collision at t={ep.t[k]}"
        for j in range(ep.others.shape[1]):  # traffic among itself
            rest = np.delete(ep.others[k], j, 0)
            assert not boxes_overlap(ep.others[k, j], rest).any()


def test_speed_bounds(run):
    _, ep = run
    v = ep.ego[:, 3]
    assert v.min() >= 0 and v.max() <= 1.2 * PROFILE.cruise
    assert v.mean() > 0.4 * PROFILE.cruise  # it does drive


def test_turn_commands_are_followed_by_turns(run):
    """Each LEFT/RIGHT span turns the ego > 45 deg that way, mostly within 6 s of its onset."""
    _, ep = run
    yaw, c = np.unwrap(ep.ego[:, 2]), ep.command
    starts = np.flatnonzero(np.diff(c.astype(int)) != 0) + 1
    ends = np.append(starts[1:], len(c))
    times, seen = [], set()
    for a, b in zip(starts, ends):
        if c[a] == FORWARD or b == len(c):
            continue
        turn = (1 if c[a] == LEFT else -1) * (yaw[a:b + 1] - yaw[a])
        assert turn.max() > np.radians(45), f"command {c[a]} at t={ep.t[a]} not followed by a turn"
        times.append(np.argmax(turn > np.radians(45)) * 0.1)
        seen.add(int(c[a]))
    assert seen == {LEFT, RIGHT}
    assert np.median(times) < 6.0


def test_same_rng_same_episode():
    town = make_town(TownConfig(seed=1, blocks=(2, 2)))
    a, b = (simulate(town, PROFILE, 10.0, 3, np.random.default_rng(5)) for _ in range(2))
    assert np.array_equal(a.ego, b.ego) and np.array_equal(a.others, b.others)


def test_expert_reaches_the_goal_of_a_given_route():
    town = make_town(TownConfig(seed=2, blocks=(3, 3)))
    world = TrafficWorld(town, PROFILE, np.random.default_rng(0))
    route = LaneGraph(town).random_route(np.random.default_rng(1), 5)
    world.reset(4, route=route)
    goal = world.goal
    assert goal is not None
    for _ in range(1200):
        world.step()
        assert not world.ego_collides()
    assert np.hypot(*(world.ego[:2] - goal)) < 5.0 and world.ego[3] < 0.1
    done, length = world.progress
    assert done == pytest.approx(length, abs=5.0)
    with pytest.raises(SelfdError, match="route"):
        world.reset(0, route=[route[0], route[0] ^ 1])  # a U-turn


def test_stops_behind_a_parked_car_in_its_lane():
    town = make_town(TownConfig(seed=3, blocks=(2, 2), parked_density=0.0))
    world = TrafficWorld(town, PROFILE, np.random.default_rng(0))
    lanes = world.lanes
    de = int(np.argmax([len(lane) for lane in lanes.lanes]))
    lane = lanes.lanes[de]
    d = lane[81] - lane[80]
    world.parked = np.array([[*lane[80], np.arctan2(d[1], d[0]), 4.5, 1.9]])  # 40 m on, in the lane
    world.reset(0, route=[de, int(lanes.options(de)[0])])
    for _ in range(300):
        world.step()
        assert not world.ego_collides()
    gap = np.hypot(*(world.ego[:2] - lane[80])) - 4.5
    assert world.ego[3] < 0.1 and 0.5 < gap < 6.0


def test_traffic_avoids_an_externally_braking_ego():
    town = make_town(TownConfig(seed=4, blocks=(2, 2)))
    world = TrafficWorld(town, PROFILE, np.random.default_rng(3))
    world.reset(6)
    for _ in range(400):
        world.step((0.0, -4.0))  # closed-loop style: the ego stops dead in its lane
        assert not world.ego_collides()
    assert world.ego[3] == 0.0 and world.command in (LEFT, FORWARD, RIGHT)


def _dense_leads(world, pts, ahead):
    """_leads over every pair of vehicles (it skips the pairs too far apart to hit)."""
    x, (length, width), n = world.state, world.size.T, len(world.state)
    q = _axis_points(np.column_stack([x[:, :3], world.size])).reshape(-1, 2)
    d2 = (pts[..., 0, None] - q[:, 0]) ** 2 + (pts[..., 1, None] - q[:, 1]) ** 2
    k = d2.argmin(1)
    dmin = np.take_along_axis(d2, k[:, None], 1)[:, 0].reshape(n, n, -1)
    thr = ((width[:, None] + width[None]) / 2 + MARGIN) ** 2
    hit = np.where(dmin < thr[..., None], np.take_along_axis(ahead, k, 1).reshape(n, n, -1), np.inf)
    s_hit = hit.min(-1)
    np.fill_diagonal(s_hit, np.inf)
    j = s_hit.argmin(1)
    return s_hit[np.arange(n), j] - length / 2, x[j, 3] * np.maximum(np.cos(x[j, 2] - x[:, 2]), 0.0)


def test_leads_equal_the_dense_computation():
    town = make_town(TownConfig(seed=4, blocks=(2, 2)))
    world = TrafficWorld(town, PROFILE, np.random.default_rng(3))
    world.reset(8)
    rng, followed = np.random.default_rng(0), 0
    for n in range(300):
        pts, ahead, _, _ = world._look_ahead()
        if n % 3 == 0:  # and vehicles crowded into a few metres, where every pair is near
            world.state[:, :2] = world.state[0, :2] + rng.normal(0, 4, (len(world.state), 2))
        gap, v_lead = world._leads(pts, ahead)
        want_gap, want_v = _dense_leads(world, pts, ahead)
        assert np.array_equal(gap, want_gap) and np.array_equal(v_lead, want_v)
        followed += np.isfinite(gap).sum()
        world.step()
    assert followed > 100


def test_bad_profile_raises():
    with pytest.raises(SelfdError, match="DriverProfile"):
        DriverProfile(cruise=-1.0)
