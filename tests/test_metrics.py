"""Open-loop metrics (ADE, FDE, SAT collisions, subsets), write_json and predict."""
from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
import torch

from selfd.core.io import write_json
from selfd.errors import SelfdError
from selfd.evaluate.metrics import (ade, boxes_overlap, collides, evaluate_open_loop, fde, open_loop_tables,
                                    path_headings)
from selfd.evaluate.predict import predict
from test_train import ToyDataset, ToyPlanner

K = 5
STRAIGHT = np.stack([2.5 * np.arange(1, K + 1), np.zeros(K)], -1)  # 5 m/s ahead: x = 2.5 .. 12.5
CAR = (4.5, 1.9)


def parked(x: float, y: float, yaw: float = 0.0) -> np.ndarray:
    """One agent standing at (x, y) for all K steps: (K, 1, 5)."""
    return np.tile(np.array([x, y, yaw, *CAR]), (K, 1, 1))


def test_ade_fde_hand_computed():
    pred = np.array([[[0, 0], [1, 0], [2, 0]], [[3, 4], [1, 1], [0, 0]]], float)
    gt = np.array([[[0, 0], [1, 1], [2, 3]], [[0, 0], [1, 1], [3, 4]]], float)
    # errors: sample 0 -> 0, 1, 3 ; sample 1 -> 5, 0, 5
    assert ade(pred, gt) == pytest.approx((0 + 1 + 3 + 5 + 0 + 5) / 6)
    assert fde(pred, gt) == pytest.approx((3 + 5) / 2)
    assert ade(pred[0], pred[0]) == 0.0
    with pytest.raises(SelfdError):
        ade(pred, gt[:, :2])


def test_straight_plan_through_parked_car_collides_beside_does_not():
    assert collides(STRAIGHT, parked(10.0, 0.0))
    assert collides(STRAIGHT, parked(10.0, 1.8))  # widths 0.95 + 0.95 > 1.8: side swipe
    assert not collides(STRAIGHT, parked(10.0, 4.0))
    assert not collides(STRAIGHT, parked(25.0, 0.0))  # beyond the plan's reach
    assert not collides(STRAIGHT, None)


def test_crossing_car_collides_only_when_times_match():
    t = np.arange(K)
    ego_there = 3  # the plan reaches x = 10 at step index 3

    def crossing(at: int) -> np.ndarray:  # drives along +y through (10, 0) at step `at`
        y = 6.0 * (t - at)
        boxes = [np.full(K, 10.0), y, np.full(K, np.pi / 2), *(np.full(K, v) for v in CAR)]
        return np.stack(boxes, -1)[:, None]

    assert collides(STRAIGHT, crossing(ego_there))
    assert not collides(STRAIGHT, crossing(1))
    assert not collides(STRAIGHT, crossing(0))


def test_heading_follows_the_path():
    left = np.stack([np.zeros(K), 2.5 * np.arange(1, K + 1)], -1)  # driving along +y
    np.testing.assert_allclose(path_headings(left), np.pi / 2)
    # the ego box turned sideways is 1.9 m wide along x: 0.95 + 0.95 < 2.2 clears (a forward box would hit)
    assert not collides(left, parked(2.2, 10.0, np.pi / 2))
    assert collides(left, parked(1.5, 10.0, np.pi / 2))
    np.testing.assert_allclose(path_headings(np.zeros((K, 2))), 0.0)  # standing still: no tangent, yaw 0
    bend = np.array([[1, 0], [1, 0], [1, 1], [1, 1], [0, 1]], float)  # stops keep the last heading
    np.testing.assert_allclose(path_headings(bend), [0, 0, np.pi / 2, np.pi / 2, np.pi])


def test_oriented_boxes_separating_axis():
    square = np.array([0, 0, 0, 2, 2], float)
    diamond = np.array([1.9, 1.9, np.pi / 4, 2, 2], float)  # axis-aligned bounds overlap, the boxes don't
    assert not boxes_overlap(square, diamond)
    assert boxes_overlap(square, np.array([1.2, 1.2, np.pi / 4, 2, 2]))
    grid = boxes_overlap(square[None], np.stack([diamond, square]))  # broadcasting
    assert grid.tolist() == [False, True]


def test_nan_agent_rows_ignored_and_bad_shapes():
    agents = np.concatenate([parked(10.0, 0.0), parked(10.0, 6.0)], axis=1)
    agents[:, 0] = np.nan  # the parked car in the path is not observed
    assert not collides(STRAIGHT, agents)
    assert not collides(STRAIGHT, np.full((K, 3, 5), np.nan))
    assert not collides(STRAIGHT, np.zeros((K, 0, 5)))
    with pytest.raises(SelfdError):
        collides(STRAIGHT, np.zeros((K - 1, 1, 5)))


def _four_samples():
    gt = np.stack([STRAIGHT] * 4)
    pred = gt.copy()
    pred[1, :, 1] += 1.0  # 1 m off at every step
    pred[3, -1, 0] += 2.0  # 2 m off at the end only
    agents = [parked(10.0, 0.0), None, np.zeros((K, 0, 5)), parked(10.0, 4.0)]
    meta = pd.DataFrame({"time_of_day": ["day", "night", "night", "day"], "labelled": [True] * 4})
    return pred, gt, agents, meta


def test_evaluate_open_loop_subsets():
    pred, gt, agents, meta = _four_samples()
    subsets = {"night": "time_of_day==night", "day": ("time_of_day", "day"),
               "first": np.array([True, False, False, False]), "labelled": "labelled==True",
               "dusk": "time_of_day==dusk"}
    m = evaluate_open_loop(pred, gt, agents, meta, subsets)
    assert m["all"] == pytest.approx({"ade": (5 + 2) / 20, "fde": 3 / 4, "coll": 100 / 3, "n": 4})
    assert m["night"] == pytest.approx({"ade": 0.5, "fde": 0.5, "coll": 0.0, "n": 2})  # sample 1 has no boxes
    assert m["day"]["coll"] == pytest.approx(50.0) and m["day"]["fde"] == pytest.approx(1.0)
    assert m["first"]["coll"] == 100.0 and m["first"]["n"] == 1
    assert m["labelled"]["n"] == 4
    assert m["dusk"]["n"] == 0 and math.isnan(m["dusk"]["ade"])


def test_evaluate_open_loop_bad_subsets():
    pred, gt, agents, meta = _four_samples()
    for spec in ("weather==rain", "night", np.ones(3, bool), np.ones(4)):
        with pytest.raises(SelfdError):
            evaluate_open_loop(pred, gt, agents, meta, {"bad": spec})
    with pytest.raises(SelfdError):
        evaluate_open_loop(pred, gt, agents[:3], meta)


def test_per_scene_tables_weight_back_to_the_subset():
    pred, gt, agents, meta = _four_samples()
    meta = meta.assign(scene=[7, 7, 9, 9])   # ids become strings; scene 7 is day + night
    overall, scenes = open_loop_tables(pred, gt, agents, meta, {"night": "time_of_day==night"})
    assert overall == evaluate_open_loop(pred, gt, agents, meta, {"night": "time_of_day==night"})
    for subset, table in scenes.items():
        assert sum(s["n"] for s in table.values()) == overall[subset]["n"]
        mean = sum(s["n"] * s["ade"] for s in table.values()) / overall[subset]["n"]
        assert mean == pytest.approx(overall[subset]["ade"])
    assert sorted(scenes["all"]) == ["7", "9"] and scenes["night"]["7"]["n"] == 1
    assert scenes["all"]["7"]["coll"] == 100.0 and scenes["all"]["9"]["coll"] == 0.0  # sample 1 has no boxes
    assert open_loop_tables(pred, gt, agents, meta.drop(columns="scene"))[1] == {}


def test_write_json_is_strict_and_atomic(tmp_path):
    pred, gt, agents, meta = _four_samples()
    m = evaluate_open_loop(pred, gt, agents, meta, {"dusk": "time_of_day==dusk"})
    m["extra"] = {"x": np.float32(1.5), "k": np.int64(3)}
    path = write_json(m, tmp_path / "sub" / "metrics.json")
    back = json.loads(path.read_text())
    assert back["dusk"]["ade"] is None and back["all"]["n"] == 4 and back["extra"] == {"x": 1.5, "k": 3}
    assert [p.name for p in path.parent.iterdir()] == ["metrics.json"]


def test_predict_shapes_order_and_mode():
    data = ToyDataset(n=13)
    model = ToyPlanner()
    out = predict(model, data, batch_size=5, device="cpu")
    assert out["waypoints"].shape == (13, K, 2) and out["waypoints"].dtype == np.float32
    assert out["quality"].shape == (13,) and ((out["quality"] > 0) & (out["quality"] < 1)).all()
    np.testing.assert_array_equal(out["index"], np.arange(13))
    assert model.training  # restored
    model.eval()
    with torch.no_grad():
        ref = model(data.image, data.speed, data.command)["waypoints"].numpy()
    np.testing.assert_allclose(out["waypoints"], ref, atol=1e-5)
    with pytest.raises(SelfdError):
        predict(model, ToyDataset(n=0), batch_size=4, device="cpu")
