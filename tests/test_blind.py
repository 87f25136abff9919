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
from selfd.stages.blind import fit_blind, load_model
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


def test_fit_is_exact_on_a_quadratic_in_speed_and_per_command():
    speeds = np.tile(np.linspace(0, 12, 30), 3)
    commands = np.repeat([LEFT, FORWARD, RIGHT], 30)
    plans = np.stack([plan_of(s, c) for s, c in zip(speeds, commands)])
    fit = fit_blind(speeds, commands, plans, degree=2, samples_per_term=5)
    for c, name in enumerate(COMMANDS):
        coef = np.array(fit["commands"][name]["coef"])
        assert coef.shape == (3, 2 * K) and fit["commands"][name]["n"] == 30
        np.testing.assert_allclose((np.array([1.0, 7.0, 49.0]) @ coef).reshape(K, 2), plan_of(7.0, c), atol=1e-6)


def test_few_samples_fall_back_to_fewer_terms_and_none_to_every_command():
    speeds = np.r_[np.linspace(0, 10, 20), [3.0, 5.0]]
    commands = np.r_[np.full(20, FORWARD), [LEFT, LEFT]]
    plans = np.stack([plan_of(s, c) for s, c in zip(speeds, commands)])
    fit = fit_blind(speeds, commands, plans, degree=2, samples_per_term=5)["commands"]
    left = np.array(fit["left"]["coef"])
    assert not left[1:].any()  # 2 samples: a constant, their mean plan
    np.testing.assert_allclose(left[0].reshape(K, 2), plans[20:].mean(0), atol=1e-9)
    assert fit["right"]["n"] == 0 and np.array(fit["right"]["coef"])[2].any()  # the fit over all 22
    with pytest.raises(SelfdError, match="no labelled samples"):
        fit_blind([], [], np.zeros((0, K, 2)))


def test_stage_then_evaluate_stage_recovers_the_plans(tmp_path):
    speeds = np.linspace(1, 11, 24)
    commands = np.arange(24) % 3
    write_source(tmp_path / "data" / "store", speeds, commands)
    (tmp_path / "blind").mkdir()
    get_stage("blind").fn({"degree": 2, "samples_per_term": 2}, {"data": tmp_path / "data"}, tmp_path / "blind",
                          StageContext())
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
    assert blind.metrics.keys() == bev.metrics.keys() == {"nuscenes_singapore", "nuscenes_boston"}
    for target, node in blind.metrics.items():  # the same evaluation, of another checkpoint
        other = bev.metrics[target]
        assert (node.stage, node.config, node.inputs["data"]) == (other.stage, other.config, other.inputs["data"])
        assert node.inputs["checkpoint"] == blind.nodes["blind"].ref
    assert row_label("blind", BY_NAME["architecture"]).startswith("Blind (speed + command regression, no image)")


@pytest.mark.slow  # ~45 s on a busy 2-core machine (rendering, a ResNet, MLflow)
def test_blind_row_logs_the_same_metric_keys_as_a_bev_row(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = sweep(["+table=architecture", *SMOKE, "rows=[blind,bev_none]"])
    assert not result.failed and len(result.logged) == 2
    keys = {r.data.tags["row"]: set(r.data.metrics) for r in runs(tmp_path, "architecture")[1]}
    assert keys["blind"] == keys["bev_none"] and "nuscenes_boston/all/ade" in keys["blind"]


def test_learning_curve_points_name_their_recipe(tmp_path):
    from benchmarks.learning_curve import _setting, main
    out = tmp_path / "lc"
    main(["points=1x1", f"out={out}", f"cache_dir={tmp_path / 'cache'}", *SMOKE])
    point, = json.loads(out.with_suffix(".json").read_text())
    assert point["rig_jitter"] == [0.34, 0.1] and out.with_suffix(".png").stat().st_size > 0
    assert _setting(point) == "resnet18_w16 48x32 constant lr, rig jitter 0.34/0.1"   # the smoke profile's
    assert _setting({"backbone": "resnet18", "image_size": [128, 72]}) == "resnet18 128x72 constant lr"
