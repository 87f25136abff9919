"""The blind control: its fit, its stage through the evaluate stage, and its row in a sweep."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from test_sweep import SMOKE, runs, sweep

from selfd.data.schema import COMMANDS, FORWARD, K, LEFT, RIGHT, Sample
from selfd.data.store import StoreWriter
from selfd.errors import SelfdError
from selfd.report.layouts import BY_NAME, row_label
from selfd.stages import StageContext, get_stage
from selfd.evaluate.blind import fit_member, folds_of, predict, select
from selfd.stages.blind import load_model
from selfd.stages.evaluate import evaluate_stage
from selfd.sweep.cells import expand

pytestmark = pytest.mark.usefixtures("one_thread")
W, H = 32, 32
T = np.arange(1, K + 1) * 0.5


def plan_of(speed: float, command: int) -> np.ndarray:
    """A known plan, quadratic in speed, that differs per command."""
    x = (speed + 0.05 * speed**2) * T
    y = (1 - command) * (0.5 + 0.1 * speed) * T
    return np.stack([x, y], -1)


def write_source(path, speeds, commands) -> None:
    rng = np.random.default_rng(0)
    with StoreWriter(path, source="test", config={}, image_size=(W, H)) as w:
        for i, (s, c) in enumerate(zip(speeds, commands)):
            meta = dict(dataset="nuscenes_boston", split="train", scene=f"s{i // 4}", frame=i, timestamp=float(i),
                        city="c", time_of_day="day", weather="clear")
            image = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
            w.add(Sample(image, float(s), int(c), plan_of(s, c).astype(np.float32), meta))


def jump_plans(speeds, commands) -> np.ndarray:
    """A plan per command that jumps at 6 m/s (stopping for a light, say): no polynomial fits it."""
    return np.stack([plan_of(1.0, c) for c in commands]) + np.where(np.asarray(speeds) > 6, 3.0, 0.0)[:, None, None]


def _fit(candidate, speeds, commands, plans, samples_per_term=10):
    return fit_member(candidate, speeds, commands, plans.reshape(len(plans), -1), samples_per_term)


def test_poly_is_exact_on_a_quadratic_in_speed_and_per_command():
    speeds = np.tile(np.linspace(0, 12, 30), 3)
    commands = np.repeat([LEFT, FORWARD, RIGHT], 30)
    plans = np.stack([plan_of(s, c) for s, c in zip(speeds, commands)])
    state = _fit("poly2", speeds, commands, plans, samples_per_term=5)
    for c in (LEFT, FORWARD, RIGHT):
        assert np.array(state["commands"][COMMANDS[c]]).shape == (3, 2 * K)
        np.testing.assert_allclose(predict(state, [7.0], [c]).reshape(K, 2), plan_of(7.0, c), atol=1e-6)


def test_few_samples_fall_back_to_fewer_terms_and_none_to_every_command():
    speeds = np.r_[np.linspace(0, 10, 20), [3.0, 5.0]]
    commands = np.r_[np.full(20, FORWARD), [LEFT, LEFT]]
    plans = np.stack([plan_of(s, c) for s, c in zip(speeds, commands)])
    fit = _fit("poly2", speeds, commands, plans, samples_per_term=5)["commands"]
    left = np.array(fit["left"])
    assert not left[1:].any()  # 2 samples: a constant, their mean plan
    np.testing.assert_allclose(left[0].reshape(K, 2), plans[20:].mean(0), atol=1e-9)
    assert np.array(fit["right"])[2].any()  # no right turn: the fit over all 22
    knn = _fit("knn5", speeds, commands, plans)  # k above a command's count: all of its frames
    np.testing.assert_allclose(predict(knn, [4.0], [LEFT]).reshape(K, 2), plans[20:].mean(0))
    with pytest.raises(SelfdError, match="no labelled samples"):
        fit_member("poly1", [], [], np.zeros((0, 2 * K)))
    with pytest.raises(SelfdError, match="expected polyD, knnK or mlpH"):
        fit_member("tree3", speeds, commands, plans.reshape(22, -1))


def test_knn_and_mlp_follow_a_plan_no_polynomial_can():
    rng = np.random.default_rng(0)
    speeds = rng.uniform(0, 12, 600)
    commands = rng.integers(0, 3, 600)
    plans = jump_plans(speeds, commands)
    query, c = np.array([3.0, 9.0]), np.array([FORWARD, FORWARD])
    truth = jump_plans(query, c)
    for candidate, tolerance in (("knn10", 1e-6), ("mlp64", 0.3)):
        got = predict(_fit(candidate, speeds, commands, plans), query, c).reshape(truth.shape)
        assert np.abs(got - truth).max() < tolerance, candidate
    linear = predict(_fit("poly1", speeds, commands, plans), query, c).reshape(truth.shape)
    assert np.abs(linear - truth).max() > 0.3  # which is why the family has more than polynomials


def test_cross_validation_holds_out_whole_scenes_and_picks_the_better_member():
    scenes = np.repeat([f"s{i}" for i in range(20)], 8)
    fold = folds_of(scenes, 5)
    assert all(len(set(fold[scenes == s])) == 1 for s in set(scenes)) and set(fold) == set(range(5))
    rng = np.random.default_rng(1)
    speeds, commands = rng.uniform(0, 12, 160), rng.integers(0, 3, 160)
    linear = np.stack([plan_of(s, c) for s, c in zip(speeds, commands)])
    assert select(["poly1", "knn10"], speeds, commands, jump_plans(speeds, commands), scenes)["chosen"] == "knn10"
    picked = select(["poly2", "knn10"], speeds, commands, linear + rng.normal(0, 0.3, linear.shape), scenes)
    assert picked["chosen"] == "poly2" and set(picked["cv"]) == {"poly2", "knn10"}
    assert sorted(set(folds_of(["a", "b", "c"], 5))) == [0, 1, 2]  # fewer scenes than folds: a fold each
    one = select(["poly1", "knn10"], speeds, commands, linear, ["s0"] * 160)  # one scene: no CV, the first
    assert one["chosen"] == "poly1" and np.isnan(one["cv"]["knn10"])


def test_stage_then_evaluate_stage_recovers_the_plans(tmp_path):
    speeds = np.linspace(1, 11, 24)
    commands = np.arange(24) % 3
    write_source(tmp_path / "data" / "store", speeds, commands)
    (tmp_path / "blind").mkdir()
    config = {"candidates": ["poly1", "poly2"], "folds": 3, "samples_per_term": 2, "seed": 0}
    get_stage("blind").fn(config, {"data": tmp_path / "data"}, tmp_path / "blind", StageContext())
    cv = json.loads((tmp_path / "blind" / "metrics.json").read_text())
    assert set(cv["cv"]) == {"poly1", "poly2"} and cv["chosen"] == {"poly2": cv["cv"]["poly2"]}
    model = load_model(tmp_path / "blind")
    out = model(None, torch.tensor([4.0, 4.0]), torch.tensor([LEFT, RIGHT]))
    np.testing.assert_allclose(out["waypoints"].numpy(), np.stack([plan_of(4.0, LEFT), plan_of(4.0, RIGHT)]),
                               atol=1e-4)
    (tmp_path / "eval").mkdir()
    evaluate_stage({"subsets": {}}, {"checkpoint": tmp_path / "blind", "data": tmp_path / "data"},
                   tmp_path / "eval", StageContext())
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())["all"]
    assert metrics["n"] == 24 and metrics["ade"] < 1e-4 and metrics["fde"] < 1e-4


def test_blind_row_is_evaluated_as_the_bev_rows_are():
    cells = {c.row: c for c in expand(["+table=architecture", *SMOKE, "rows=[blind,bev_none]"])}
    blind, bev = cells["blind"].plan, cells["bev_none"].plan
    assert blind.nodes["blind"].inputs == {"data": bev.nodes["prepare.nuscenes_boston.train"].ref}
    assert blind.metrics.keys() - {"blind"} == bev.metrics.keys() == {"nuscenes_singapore", "nuscenes_boston"}
    assert blind.metrics["blind"] == blind.nodes["blind"]  # blind/cv/<candidate>: the members' CV scores
    for target, node in ((t, n) for t, n in blind.metrics.items() if t != "blind"):  # the same evaluation
        other = bev.metrics[target]
        assert (node.stage, node.config, node.inputs["data"]) == (other.stage, other.config, other.inputs["data"])
        assert node.inputs["checkpoint"] == blind.nodes["blind"].ref
    assert row_label("blind", BY_NAME["architecture"]).startswith("Blind (the strongest fit on speed + command")


@pytest.mark.slow  # ~45 s on a busy 2-core machine (rendering, a ResNet, MLflow)
def test_blind_row_logs_the_same_metric_keys_as_a_bev_row(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = sweep(["+table=architecture", *SMOKE, "rows=[blind,bev_none]"])
    assert not result.failed and len(result.logged) == 2
    keys = {r.data.tags["row"]: set(r.data.metrics) for r in runs(tmp_path, "architecture")[1]}
    def evaluations(row):  # <target>/<subset>/<metric> (the rest: each row's own stages' curves and times)
        return {k for k in keys[row] if k.startswith("nuscenes_")}
    assert evaluations("blind") == evaluations("bev_none")
    assert "nuscenes_boston/all/ade" in keys["blind"]  # (the smoke split is one scene: no CV scores)


def test_learning_curve_points_name_their_recipe(tmp_path):
    from benchmarks.learning_curve import _setting, main
    out = tmp_path / "lc"
    main(["points=1x1", f"out={out}", f"cache_dir={tmp_path / 'cache'}", *SMOKE])
    point, = json.loads(out.with_suffix(".json").read_text())
    assert point["rig_jitter"] == [0.34, 0.1] and out.with_suffix(".png").stat().st_size > 0
    assert _setting(point) == "resnet18_w16 48x32 constant lr, rig jitter 0.34/0.1"   # the smoke profile's
    assert _setting({"backbone": "resnet18", "image_size": [128, 72]}) == "resnet18 128x72 constant lr"


def test_the_report_names_the_blind_member_each_seed_chose():
    import pandas as pd

    from selfd.report.render import blind_note
    runs = pd.DataFrame({"tags.row": ["blind", "blind", "bev_none"],
                         "metrics.blind/cv/poly1": [1.10, 1.12, None], "metrics.blind/cv/knn20": [0.95, 0.97, None],
                         "metrics.blind/chosen/knn20": [0.95, 0.97, None]})
    note = blind_note(runs)
    assert "knn20 in 2 seed(s)" in note and note.endswith("knn20 0.960, poly1 1.110.")
    assert blind_note(runs[runs["tags.row"] == "bev_none"]) == "" and blind_note(pd.DataFrame()) == ""
