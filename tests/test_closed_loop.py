"""Closed-loop evaluation: LBC's controller, the runner's NoCrash metrics, the suites and the
CARLA backend's server-free parts."""
from __future__ import annotations

import sys
import types
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from selfd.core.camera import Camera
from selfd.data.schema import FORWARD, LEFT, RIGHT
from selfd.errors import SelfdError
from selfd.evaluate import carla_backend as cb
from selfd.evaluate.closed_loop import (SITUATIONS, ClosedLoopConfig, EpisodeResult, ExpertPolicy, RouteMonitor,
                                        collisions_per_10km, planner_policy, run_episode,
                                        score_trace, situation, summarize)
from selfd.evaluate.controller import Controller, ControllerConfig, fit_circle, pursuit_steer, target_speed
from selfd.evaluate.suites import (NOCRASH_REGULAR, load_town, make_routes, pick_records, route_length,
                                   run_suite, suite_samples)
from selfd.world.appearance import Appearance, get_palette
from selfd.world.routes import LaneGraph
from selfd.world.scene import VEHICLE, Boxes
from selfd.world.town import TownConfig, make_town
from selfd.world.traffic import step as bicycle_step

CAMERA = Camera(64, 36, fov_deg=90.0, mount_height=1.4, pitch_deg=0.0)
DAY = Appearance(get_palette("boston"))
FAST = ClosedLoopConfig(timeout_slack=5.0)


def straight(speed: float):
    """A policy that always plans straight ahead at `speed`."""
    return lambda image, v, command: np.column_stack([speed * 0.5 * np.arange(1, 6), np.zeros(5)])


@pytest.fixture(scope="module")
def town():
    return make_town(TownConfig(seed=7, blocks=(2, 2), curve_fraction=0.0))


def two_edge_route(lanes: LaneGraph, commands: tuple[int, ...]) -> list[int]:
    """The longest two-lane route whose intersection has one of the commands."""
    pairs = [(a, int(b)) for a in range(len(lanes)) for b in lanes.options(a) if lanes.turn(a, int(b))[1] in commands]
    return list(max(pairs, key=lambda p: route_length(lanes, list(p))[0]))


# ---- controller ----

def test_target_speed_from_waypoint_spacing():
    wp = np.column_stack([np.arange(1, 6) * 2.5, np.zeros(5)])
    assert target_speed(wp, 0.5) == pytest.approx(5.0)
    assert target_speed(np.array([[3.0, 4.0]]), 0.5) == pytest.approx(10.0)  # one point: from the origin


def test_fit_circle_and_pursuit_steer_reach_the_aim():
    angle = np.linspace(0.1, 1.0, 6)
    centre, radius = fit_circle(np.column_stack([20 * np.cos(angle) + 3, 20 * np.sin(angle) - 1]))
    assert radius == pytest.approx(20.0) and centre == pytest.approx([3.0, -1.0])
    assert fit_circle(np.column_stack([np.arange(5.0), 2 * np.arange(5.0)])) is None  # collinear
    for aim in (np.array([8.0, 2.0]), np.array([5.0, -2.5])):  # the bicycle model passes through aim
        s, best = np.array([0.0, 0.0, 0.0, 1.0]), np.inf
        for _ in range(2000):
            s = bicycle_step(s, pursuit_steer(aim, 2.7), 0.0, 0.01, 2.7)
            best = min(best, np.hypot(*(s[:2] - aim)))
        assert best < 0.02


def test_controller_steers_toward_the_plan_and_brakes_for_a_stop():
    c = Controller()
    wp = np.column_stack([np.arange(1, 6) * 3.0, np.zeros(5)])
    steer, accel = c.step(wp, 0.0, FORWARD)
    assert steer == pytest.approx(0.0, abs=1e-9) and accel > 0
    left = np.column_stack([np.arange(1, 6) * 3.0, 0.08 * (np.arange(1, 6) * 3.0) ** 2])
    assert c.step(left, 6.0, LEFT)[0] > 0.05 and c.step(left * [1, -1], 6.0, RIGHT)[0] < -0.05
    assert c.step(wp, 9.0, FORWARD)[1] < 0  # faster than the plan: slow down
    assert c.step(np.zeros((5, 2)), 5.0, FORWARD) == (0.0, -ControllerConfig().brake_accel)
    with pytest.raises(SelfdError, match="waypoints"):
        c.step(np.full((5, 2), np.nan), 1.0, FORWARD)
    with pytest.raises(SelfdError, match="ControllerConfig"):
        ControllerConfig(max_accel=-1.0)


# ---- the runner ----

@pytest.mark.parametrize("commands", [(FORWARD,), (LEFT, RIGHT)], ids=["straight", "turning"])
def test_expert_waypoints_through_the_controller_succeed(town, commands):
    lanes = LaneGraph(town)
    route = two_edge_route(lanes, commands)
    res = run_episode(ExpertPolicy(), town, route, DAY, CAMERA, n_traffic=0, seed=1)
    assert res.outcome == "success" and res.success and res.collisions == 0
    assert res.route_completion == 100.0 and res.distance > 0.9 * res.route_length
    offsets = [np.hypot(*(res.route - xy).T).min() for xy in res.ego[:, :2]]
    assert max(offsets) < 0.6  # tracks the route centre line (lane half-width 1.75 m)
    assert set(res.seconds) <= set(SITUATIONS) and res.seconds["junction"] > 0 and "lead" not in res.seconds
    assert sum(res.seconds.values()) == pytest.approx(res.duration) and res.failure is None


def test_situation_junction_then_lead_then_straight():
    def world(s, entries, others):
        path = types.SimpleNamespace(maneuvers=[types.SimpleNamespace(s_entry=a, s_exit=a + 12.0) for a in entries])
        return types.SimpleNamespace(drivers=[types.SimpleNamespace(s=s, path=path)],
                                     others=np.array(others, dtype=float).reshape(-1, 5),
                                     state=np.array([[0.0, 0.0, np.pi / 2, 5.0]]))
    car_ahead = [[0.5, 12.0, np.pi / 2, 4.5, 1.9]]  # 12 m ahead (heading +y), in the lane
    assert situation(world(0.0, [8.0], car_ahead)) == "junction"  # 8 m before an intersection's entry
    assert situation(world(0.0, [40.0], car_ahead)) == "lead"
    assert situation(world(0.0, [40.0], [[4.0, 12.0, 0.0, 4.5, 1.9]])) == "straight"  # the next lane
    assert situation(world(0.0, [40.0], [[0.0, -8.0, 0.0, 4.5, 1.9]])) == "straight"  # behind
    assert situation(world(0.0, [], [])) == "straight"


def test_stop_policy_times_out_with_no_progress(town):
    lanes = LaneGraph(town)
    route = two_edge_route(lanes, (FORWARD,))
    res = run_episode(lambda image, v, c: np.zeros((5, 2)), town, route, DAY, CAMERA, FAST, seed=2)
    assert res.outcome == "timeout" and not res.success
    assert res.route_completion < 1.0 and res.distance < 0.1 and res.collisions == 0
    assert res.duration == pytest.approx(res.route_length / 2.0 + 5.0, abs=0.11)


def test_driving_into_a_parked_car_is_a_collision():
    base = make_town(TownConfig(seed=7, blocks=(2, 2), curve_fraction=0.0, parked_density=0.0))
    lanes = LaneGraph(base)
    route = two_edge_route(lanes, (FORWARD,))
    lane = lanes.lanes[route[0]]
    d = lane[61] - lane[60]
    car = Boxes(lane[60:61].astype(np.float32), np.float32([np.arctan2(d[1], d[0])]), np.float32([[4.5, 1.9, 1.5]]),
                np.int8([VEHICLE]), np.uint8([[200, 30, 30]]))  # 30 m ahead, in the ego's lane
    town = replace(base, boxes=Boxes.concat([base.boxes, car]))
    res = run_episode(straight(6.0), town, route, DAY, CAMERA, seed=3)
    assert res.outcome == "collision" and not res.success
    assert res.collisions == 1 and res.collision_kinds == {"parked": 1} and res.failure == "collision_parked"
    assert 10.0 < res.distance < 30.0
    expert = run_episode(ExpertPolicy(), town, route, DAY, CAMERA, replace(FAST, max_stopped_s=2.0), seed=3)
    assert expert.outcome == "stuck" and expert.collisions == 0  # the expert stops behind it
    assert expert.failure == "stuck" and sum(expert.stopped.values()) >= 2.0


def test_policy_rate_and_bad_policy_output(town):
    lanes = LaneGraph(town)
    route = two_edge_route(lanes, (FORWARD,))
    calls = []

    def counting(image, v, c):
        assert image.shape == (36, 64, 3) and image.dtype == np.uint8
        calls.append(c)
        return np.zeros((5, 2))

    res = run_episode(counting, town, route, DAY, CAMERA, replace(FAST, policy_hz=2.0), seed=4)
    assert len(calls) == -(-res.steps // 5)
    with pytest.raises(SelfdError, match="policy returned shape"):
        run_episode(lambda image, v, c: np.zeros(5), town, route, DAY, CAMERA, seed=4)
    with pytest.raises(SelfdError, match="policy_hz"):
        ClosedLoopConfig(policy_hz=3.0)


def test_planner_policy_adapter():
    import torch

    from selfd.models.planner import PlannerConfig, build_planner

    torch.manual_seed(0)
    model = build_planner(PlannerConfig(kind="bev_multi", backbone="resnet18", image_size=(64, 36), hidden=16))
    policy = planner_policy(model, "cpu")
    wp = policy(np.zeros((36, 64, 3), np.uint8), 3.0, LEFT)
    assert wp.shape == (5, 2) and wp.dtype == np.float32 and not model.training
    with pytest.raises(SelfdError, match="64x36"):
        policy(np.zeros((40, 64, 3), np.uint8), 3.0, LEFT)


# ---- metrics ----

def test_collisions_per_10km_on_a_hand_made_trace():
    route = np.column_stack([np.linspace(0, 1000, 201), np.zeros(201)])
    t = np.arange(1, 1001) * 0.1
    xy = np.column_stack([t * 8.0, np.zeros_like(t)])  # 8 m/s: 800 m in 100 s
    contact = [None] * len(t)
    for a, b in ((100, 103), (400, 401), (700, 720)):  # three events, of 3, 1 and 20 frames
        contact[a:b] = ["vehicle"] * (b - a)
    keep = replace(ClosedLoopConfig(), end_on_collision=False)
    s = score_trace(route, t, xy, np.full(len(t), 8.0), contact, keep)
    assert s["collisions"] == 3 and s["distance"] == pytest.approx(800.0, abs=1e-6)
    assert collisions_per_10km(s["collisions"], s["distance"]) == pytest.approx(37.5)
    assert s["outcome"] == "timeout" and s["route_completion"] == pytest.approx(80.0, abs=0.1)
    first = score_trace(route, t, xy, np.full(len(t), 8.0), contact)
    assert first["outcome"] == "collision" and first["collisions"] == 1 and first["duration"] == pytest.approx(10.1)
    assert collisions_per_10km(0, 0.0) == 0.0 and collisions_per_10km(1, 0.0) == float("inf")


def test_route_monitor_goal_and_deviation():
    route = np.column_stack([np.linspace(0, 100, 51), np.zeros(51)])
    m = RouteMonitor(route, ClosedLoopConfig())
    assert m.timeout == pytest.approx(80.0)
    outcomes = [m.update(0.1 * k, (k * 1.0, 0.3), 10.0, None) for k in range(1, 97)]
    assert outcomes[-1] == "success" and all(o is None for o in outcomes[:-1])
    assert m.scores()["route_completion"] == 100.0
    off = RouteMonitor(route, ClosedLoopConfig())
    assert off.update(0.1, (5.0, 16.0), 5.0, None) == "off_route"
    with pytest.raises(SelfdError, match="route"):
        RouteMonitor(np.zeros((1, 2)), ClosedLoopConfig())


def test_summarize_aggregates_episodes():
    def ep(outcome, rc, metres, hits):
        return EpisodeResult(outcome, outcome == "success", rc, 300.0, metres, hits, 60.0)

    out = summarize([ep("success", 100.0, 300.0, 0), ep("collision", 40.0, 120.0, 1), ep("timeout", 10.0, 80.0, 0),
                     ep("success", 100.0, 500.0, 0)])
    assert out["sr"] == 50.0 and out["rc"] == pytest.approx(62.5)
    assert out["coll_per_10km"] == pytest.approx(1 / 1.0 * 10) and out["km"] == pytest.approx(1.0)
    assert out["success"] == 2 and out["timeout"] == 1 and out["episodes"] == 4
    # how and where the failures ended, and the share of each situation's time spent standing
    hit = EpisodeResult("collision", False, 40.0, 300.0, 120.0, 1, 60.0, {"vehicle": 1}, "lead",
                        {"lead": 10.0, "straight": 30.0}, {"lead": 4.0})
    out = summarize([hit, ep("timeout", 10.0, 80.0, 0)])
    assert out["collision_vehicle"] == 1 and out["collision_parked"] == 0
    assert out["failed_lead"] == 1 and out["failed_straight"] == 0 and out["failed_junction"] == 0
    assert out["stopped_lead"] == pytest.approx(40.0) and out["stopped_straight"] == 0.0
    assert "stopped_junction" not in out  # no episode was at a junction
    with pytest.raises(SelfdError, match="no episodes"):
        summarize([])


# ---- suites ----

def test_nocrash_suite_definition():
    s = NOCRASH_REGULAR
    assert [t.name for t in s.towns] == ["town1", "town2"] and s.town("town1").train and not s.town("town2").train
    assert len(s.weathers) == 4 and [w.name for w in s.weathers if not w.train] == ["dusk_rain"]
    routes = make_routes(s, "town2")
    assert len(routes) == 25 and routes == make_routes(s, "town2") and routes != make_routes(s, "town1")
    _, lanes = load_town(s.town("town2").config)
    for r in routes:
        length, commands = route_length(lanes, r)
        assert 250 <= length <= 500 and any(c != FORWARD for c in commands)
    with pytest.raises(SelfdError, match="unknown town"):
        s.town("town3")


def test_suite_samples_keep_the_unseen_weather_out_of_labelled_data():
    labelled = list(suite_samples(NOCRASH_REGULAR, "town1", 12, (64, 36), scene_seconds=2.0))
    unlabelled = list(suite_samples(NOCRASH_REGULAR, "town1", 16, (64, 36), labelled=False, split="unlabelled",
                                    scene_seconds=2.0))
    assert len(labelled) == 12 and {(s.meta["time_of_day"], s.meta["weather"]) for s in labelled} == {
        ("day", "clear"), ("day", "cloudy"), ("dusk", "clear")}
    assert ("dusk", "rain") in {(s.meta["time_of_day"], s.meta["weather"]) for s in unlabelled}
    assert all(s.waypoints is None and not s.meta["labelled"] for s in unlabelled)
    first = labelled[0]
    assert first.image.shape == (36, 64, 3) and first.waypoints.shape == (5, 2) and first.meta["city"] == "boston"
    assert not np.array_equal(first.image, unlabelled[0].image)  # other scenes


def test_run_suite_rows_and_artefacts(tmp_path):
    suite = replace(NOCRASH_REGULAR, n_routes=2, route_length=(60.0, 140.0))
    out = run_suite(straight(5.0), suite, "town2", image_size=(64, 36), weathers=("day_clear", "dusk_rain"),
                    cfg=replace(FAST, policy_hz=5.0), artefacts_dir=tmp_path, record=1)
    assert out["episodes"] == 4 and len(out["rows"]) == 4 and set(out["by_weather"]) == {"day_clear", "dusk_rain"}
    assert {"sr", "rc", "coll_per_10km"} <= set(out) and 0 <= out["rc"] <= 100
    assert out["by_weather"]["dusk_rain"]["episodes"] == 2
    rows = {(row["route"], row["weather"]): row for row in out["rows"]}
    assert not rows[0, "day_clear"]["unseen_weather"] and rows[0, "dusk_rain"]["unseen_weather"]
    # the first success and the first failure (episode order) are kept, nothing else
    wins = [row for row in out["rows"] if row["success"]][:1]
    losses = [row for row in out["rows"] if not row["success"]][:1]
    assert len(out["records"]) == len(wins + losses) >= 1
    strip = ["failures.png"] if out["failures"] else []  # the first failure of each kind, from above
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [Path(r[k]).name for r in out["records"] for k in ("video", "topdown")] + strip)
    assert [f["failure"] for f in out["failures"]] == list(dict.fromkeys(
        row["failure"] for row in out["rows"] if row["failure"]))
    assert all(rows[f["route"], f["weather"]]["failure"] == f["failure"] for f in out["failures"])
    assert not strip or cv2.imread(str(tmp_path / "failures.png")) is not None
    assert sum(out[k] for k in ("failed_junction", "failed_lead", "failed_straight")) == 4 - out["success"]
    for row in wins + losses:
        kind = "success" if row["success"] else "failure"
        assert Path(row["video"]).name == f"{kind}_town2_r{row['route']:02d}_{row['weather']}.mp4"
        video = cv2.VideoCapture(row["video"])
        ok, frame = video.read()
        assert ok and frame.shape[1] >= 384 and int(video.get(cv2.CAP_PROP_FRAME_COUNT)) == -(-row["steps"] // 2)
        assert cv2.imread(row["topdown"]) is not None
    assert sum(row["video"] is not None for row in out["rows"]) == len(wins + losses)


def test_pick_records_first_successes_and_failures():
    results = [EpisodeResult(o, o == "success", 0.0, 1.0, 0.0, 0, 1.0)
               for o in ("timeout", "success", "collision", "success", "stuck")]
    assert pick_records(results, 1) == [0, 1] and pick_records(results, 2) == [0, 1, 2, 3]
    assert pick_records(results[1:2], 1) == [0]  # no failure to show


# ---- CARLA backend (no server) ----

ROUTES_1 = """<routes><route id="3" town="Town02">
  <waypoint x="10" y="5" z="0.2" pitch="0" roll="0" yaw="90"/><waypoint x="10" y="25" z="0.2" yaw="90"/>
</route></routes>"""
ROUTES_2 = """<routes><route id="a" town="Town01"><waypoints>
  <position x="0" y="0" z="0"/><position x="20" y="0" z="0"/><position x="20" y="-20" z="0"/>
</waypoints></route></routes>"""


def test_carla_route_parsing(tmp_path):
    (tmp_path / "r1.xml").write_text(ROUTES_1)
    (tmp_path / "r2.xml").write_text(ROUTES_2)
    (r1,), (r2,) = cb.parse_routes(tmp_path / "r1.xml"), cb.parse_routes(tmp_path / "r2.xml")
    assert r1.id == "3" and r1.town == "Town02" and r1.points[:, 1].tolist() == [-5.0, -25.0]  # y flipped
    assert r1.yaw == pytest.approx(-np.pi / 2)  # CARLA yaw 90 (clockwise, +y) is selfd's -90 deg
    assert r2.town == "Town01" and r2.points.shape == (3, 3) and r2.yaw == pytest.approx(0.0)
    (tmp_path / "bad.xml").write_text("<routes><route id='1' town='T'><waypoint x='a' y='0' z='0'/>")
    with pytest.raises(SelfdError, match="bad.xml"):
        cb.parse_routes(tmp_path / "bad.xml")
    (tmp_path / "empty.xml").write_text("<routes/>")
    with pytest.raises(SelfdError, match="no <route>"):
        cb.parse_routes(tmp_path / "empty.xml")


def test_carla_control_mapping_and_route_command():
    cfg = cb.CarlaConfig()
    throttle, steer, brake = cb.vehicle_control(0.3, 1.75, cfg)
    assert throttle == pytest.approx(0.5) and brake == 0.0 and steer == pytest.approx(-0.3 / np.radians(70))
    assert cb.vehicle_control(-2.0, -4.0, cfg) == (0.0, pytest.approx(1.0), 0.5)  # CARLA steers + right
    east = np.column_stack([np.arange(0, 20, 0.5), np.zeros(40)])
    south = np.column_stack([np.full(41, 20.0), -np.arange(0, 20.5, 0.5)])
    north = south * [1, -1]
    assert cb.route_command(np.vstack([east, south]), 25, 5.0) == RIGHT
    assert cb.route_command(np.vstack([east, north]), 25, 5.0) == LEFT
    assert cb.route_command(np.vstack([east, east + [20, 0]]), 25, 5.0) == FORWARD


def test_carla_missing_package_and_no_server(monkeypatch):
    monkeypatch.setitem(sys.modules, "carla", None)  # import carla -> ImportError
    with pytest.raises(SelfdError, match="pip install carla"):
        cb.CarlaBackend()

    class Client:
        def __init__(self, host, port):
            pass

        def set_timeout(self, seconds):
            pass

        def get_server_version(self):
            raise RuntimeError("time-out of 10000ms while waiting for the simulator")

    monkeypatch.setitem(sys.modules, "carla", types.SimpleNamespace(Client=Client))
    with pytest.raises(SelfdError, match="no server answers at localhost:2000"):
        cb.CarlaBackend(cb.CarlaConfig(timeout_s=0.1))


def test_closed_loop_curve_points_differ_by_labels_loss_and_gain():
    """A point recorded before issue 13's changes (no labels, loss or gain) is its own point."""
    from benchmarks.closed_loop_curve import _key, parse_points
    assert parse_points("800x8@0.5,1600x12@1") == [(800, 8, 0.5), (1600, 12, 1.0)]
    old = {"profile": "laptop", "backbone": "resnet18_w16", "image_size": [96, 54], "frames": 1600, "epochs": 12,
           "recovery": 1.0, "routes": 10, "weathers": ["day_clear"], "seed": 0}
    new = old | {"labels": "centre", "points_loss": 20.0, "steer_kp": 1.4}
    assert _key(old).endswith("labels=driven points_loss=None kp=1.0") and _key(old) != _key(new)


def test_more_routes_extend_the_suite():
    """Routes beyond NoCrash's 25 are drawn alike: the first 25 of 50 are the 25 (issue 30)."""
    more = make_routes(replace(NOCRASH_REGULAR, n_routes=50), "town2")
    assert len(more) == 50 and more[:25] == make_routes(NOCRASH_REGULAR, "town2")
    assert len({tuple(r) for r in more}) == 50
    with pytest.raises(SelfdError, match="yields only"):
        make_routes(replace(NOCRASH_REGULAR, n_routes=100000), "town2", tries=50)
