"""The world's truth about web frames (selfd/labelers/truth.py), the truth labeler, and the
label_error stage (selfd/stages/label_error.py) on a tiny store of two fake clips."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from selfd.core.schema import FORWARD, Sample
from selfd.core.tracks import Horizon
from selfd.data.pseudo import label_table, write_pseudo_labels
from selfd.data.store import Store, StoreWriter
from selfd.errors import SelfdError
from selfd.labelers.truth import frame_truth
from selfd.stages import StageContext
from selfd.stages.label_error import condition_masks, label_error_stage
from selfd.stages.train import LABELS
from selfd.sweep.recipes import LABEL_ERROR

W, H, SPEED = 32, 18, 5.0
CLIPS = {"web_00000": ("night", "rain", "left", 50.0, 1.2), "web_00001": ("day", "clear", "right", 90.0, 2.4)}


def web_store(entry) -> Store:
    """Two 6 s clips driven straight at SPEED m/s, a frame every 0.5 s; their truth files beside."""
    videos = entry / "store.videos"
    videos.mkdir(parents=True)
    rng = np.random.default_rng(0)
    with StoreWriter(entry / "store", source="web", config={}, image_size=(W, H)) as w:
        for name, (tod, weather, side, fov, mount) in CLIPS.items():
            t = np.arange(0, 6.01, 0.1)
            ego = np.column_stack([SPEED * t, np.zeros_like(t), np.zeros_like(t), np.full_like(t, SPEED)])
            np.savez(videos / f"{name}.truth.npz", t=t, ego=ego, command=np.full(len(t), FORWARD, np.int8),
                     fov_deg=fov, mount_height=mount, pitch_deg=0.0, time_of_day=tod, weather=weather, handedness=side)
            (videos / f"{name}.mp4").write_bytes(b"")
            for j, stamp in enumerate(np.arange(0, 6.01, 0.5)):
                meta = dict(dataset="web", split="train", scene=f"{name}.mp4", frame=j, timestamp=float(stamp),
                            city="unknown", time_of_day="unknown", weather="unknown")
                w.add(Sample(rng.integers(0, 256, (H, W, 3), dtype=np.uint8), 0.0, FORWARD, None, meta))
    return Store(entry / "store")


def test_truth_is_what_the_expert_drove_and_needs_the_whole_horizon(tmp_path):
    store = web_store(tmp_path / "frames")
    truth = frame_truth(store, Horizon(store.horizon))
    assert truth.complete.sum() == 2 * 8  # 0.0 .. 3.5 s of each clip: the horizon ends by 6 s
    done = truth.complete
    assert np.allclose(truth.speed[done], SPEED, atol=1e-3) and (truth.command[done] == FORWARD).all()
    assert np.allclose(truth.waypoints[done][:, :, 0], SPEED * 0.5 * np.arange(1, 6), atol=1e-3)


def _labels(entry, store, rows, plans):
    table = label_table(rows, np.zeros(len(rows)), np.full(len(rows), SPEED), np.full(len(rows), FORWARD),
                        plans, np.full(len(rows), np.nan))
    write_pseudo_labels(entry / LABELS, table, store, labeler={"name": "test"}, teacher="", counts={})
    return entry


def test_label_error_against_the_truth_by_condition(tmp_path):
    store = web_store(tmp_path / "frames")
    truth = frame_truth(store, Horizon(store.horizon))
    rows = np.arange(len(store))
    plans = truth.waypoints + np.where(store.index["scene"].to_numpy() == "web_00000.mp4", 1.0, 3.0)[:, None, None] \
        * np.array([0.0, 1.0])  # night clip 1 m off to the left, day clip 3 m
    labels = _labels(tmp_path / "labels", store, rows, plans)
    out = tmp_path / "out"
    out.mkdir()
    label_error_stage(LABEL_ERROR, {"frames": tmp_path / "frames", "labels": labels}, out, StageContext())
    m = json.loads((out / "metrics.json").read_text())
    assert m["all"]["n"] == 16 and m["all"]["scenes"] == 2  # frames without a whole horizon left out
    assert m["night"]["ade"] == pytest.approx(1.0) and m["day"]["ade"] == pytest.approx(3.0)
    assert m["rain"]["n"] == m["left_hand"]["n"] == m["fov_narrow"]["n"] == m["mount_low"]["n"] == 8
    assert m["fov_wide"]["ade"] == pytest.approx(3.0) and m["fov_mid"]["n"] == 0 and "coll" not in m["all"]
    scenes = json.loads((out / "scenes.json").read_text())
    assert set(scenes["all"]) == {"web_00000.mp4", "web_00001.mp4"}


def test_what_if_labels_need_the_teacher_at_the_driven_query(tmp_path):
    store = web_store(tmp_path / "frames")
    rows = np.repeat(np.arange(4), 2)  # two queries per frame
    labels = _labels(tmp_path / "labels", store, rows, np.zeros((8, store.horizon, 2), np.float32))
    with pytest.raises(SelfdError, match="several labels per frame"):
        label_error_stage(LABEL_ERROR, {"frames": tmp_path / "frames", "labels": labels}, tmp_path, StageContext())


def test_condition_bins():
    conditions = pd.DataFrame({"time_of_day": ["day", "night", "dusk"], "weather": ["rain", "clear", "rain"],
                               "handedness": ["left", "right", "right"], "fov_deg": [45.0, 70.0, 100.0],
                               "mount_height": [1.1, 1.6, 2.6]})
    m = condition_masks(conditions, [60, 80], [1.6, 2.1])
    assert m["fov_narrow"].tolist() == [True, False, False] and m["fov_wide"].tolist() == [False, False, True]
    assert m["mount_mid"].tolist() == [False, True, False] and m["rain"].tolist() == [True, False, True]


def test_the_truth_labeler_labels_each_frame_with_its_truth(tmp_path):
    from selfd.labelers.config import LabelerConfig
    from selfd.labelers.label import label
    store = web_store(tmp_path / "frames")
    labels = label(None, store, LabelerConfig(name="truth", queries=1), tmp_path / "labels" / LABELS)
    assert len(labels) == 16 and labels.manifest["counts"]["no_future"] == 10
    out = tmp_path / "out"
    out.mkdir()
    label_error_stage(LABEL_ERROR, {"frames": tmp_path / "frames", "labels": tmp_path / "labels"}, out, StageContext())
    assert json.loads((out / "metrics.json").read_text())["all"]["ade"] == pytest.approx(0.0, abs=1e-6)


def test_a_table_as_grouped_bars(tmp_path):
    from selfd.report.bars import plot_bars
    from selfd.report.table_conf import load_specs
    spec = next(s for s in load_specs() if s.name == "label_error")
    assert spec.figure.kind == "bars"
    runs = pd.DataFrame([{"run_id": f"{row}-{seed}", "start_time": seed, "tags.row": row, "tags.seed": str(seed),
                          "tags.profile": "laptop", "tags.data": "synthetic", "metrics.web/all/ade": 1.0 + seed,
                          "metrics.web/night/ade": 2.0, "metrics.web/all/fde": 3.0}
                         for row in ("vo", "no_whatif") for seed in (0, 1)])
    path = plot_bars(runs, spec, tmp_path / "bars.png")
    assert path.read_bytes()[:4] == b"\x89PNG"
    assert plot_bars(runs.iloc[:0], spec, tmp_path / "none.png") is None
