"""Pseudo-labelers and pseudo-labelled sets: query sampling, shared-backbone queries, the quality
filter, determinism, the set's round trip and atomic write, and the VO-driven labelers."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from selfd.data.adapters.video import iter_samples as video_samples
from selfd.data.pseudo import LABELS, PseudoLabelDataset, PseudoLabels, is_complete
from selfd.data.schema import K, Sample
from selfd.data.store import Store, StoreWriter
from selfd.errors import SelfdError
from selfd.labelers.config import LabelerConfig
from selfd.labelers.label import label
from selfd.labelers.sampling import prior_queries, source_distribution, uniform_queries
from selfd.models import PlannerConfig, build_planner
from selfd.train.loop import TrainConfig, train
from selfd.vo.config import VOConfig
from selfd.vo.frames import FrameEstimates, estimate_frames
from selfd.world.generate import SplitSpec, setup_scene

W, H = 64, 36
CHI2_2DF_999 = 13.816  # chi-square critical value, 2 degrees of freedom, p = 0.001
KS_999 = 1.949  # two-sample Kolmogorov-Smirnov c(alpha) at alpha = 0.001


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def teacher():
    torch.manual_seed(0)
    return build_planner(PlannerConfig(backbone="resnet18", image_size=(W, H), hidden=32)).eval()


def meta(i: int, dataset: str, labelled: bool) -> dict:
    return dict(dataset=dataset, split="train", scene=f"s{i // 5}", frame=i, timestamp=0.5 * i, city="c",
                time_of_day="day", weather="clear", labelled=labelled)


def write_store(path: Path, n: int, labelled: bool, speeds=None, commands=None, dataset="web") -> Store:
    rng = np.random.default_rng(n)
    with StoreWriter(path, source="test", config={}, image_size=(W, H)) as w:
        for i in range(n):
            image = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
            wp = rng.normal(size=(K, 2)).astype(np.float32) if labelled else None
            speed = 0.0 if speeds is None else float(speeds[i])
            command = 1 if commands is None else int(commands[i])
            w.add(Sample(image, speed, command, wp, meta(i, dataset, labelled)))
    return Store(path)


@pytest.fixture(scope="module")
def frames(tmp_path_factory) -> Store:
    return write_store(tmp_path_factory.mktemp("web") / "frames", 10, labelled=False)


def chi_square(counts: np.ndarray, expected_share: np.ndarray) -> float:
    expected = expected_share * counts.sum()
    return float(((counts - expected) ** 2 / expected).sum())


def ks_statistic(a: np.ndarray, b: np.ndarray) -> float:
    grid = np.sort(np.concatenate([a, b]))
    cdf = lambda x: np.searchsorted(np.sort(x), grid, side="right") / len(x)
    return float(np.abs(cdf(a) - cdf(b)).max())


def test_uniform_queries_cover_every_command_and_the_speed_range():
    speeds, commands = uniform_queries(600, 10, 12.0, np.random.default_rng(0))
    assert speeds.shape == commands.shape == (600, 10)
    assert 0.0 <= speeds.min() < 0.05 and 11.95 < speeds.max() <= 12.0
    counts = np.bincount(commands.ravel(), minlength=3)
    assert chi_square(counts, np.full(3, 1 / 3)) < CHI2_2DF_999
    reference = np.linspace(0.0, 12.0, 6000)  # the exact uniform CDF, finely sampled
    assert ks_statistic(speeds.ravel(), reference) < KS_999 * np.sqrt(2 / 6000)


def test_prior_queries_match_the_labelled_source_histogram(tmp_path):
    rng = np.random.default_rng(1)
    n = 300
    commands = rng.choice(3, n, p=[0.15, 0.7, 0.15])
    speeds = np.where(commands == 1, rng.normal(9.0, 1.0, n), rng.normal(4.0, 1.0, n)).clip(0)
    source = write_store(tmp_path / "src", n, labelled=True, speeds=speeds, commands=commands, dataset="boston")
    dist = source_distribution(source)
    s, c = prior_queries(400, 5, dist, np.random.default_rng(2))
    share = np.bincount(commands, minlength=3) / n
    assert chi_square(np.bincount(c.ravel(), minlength=3), share) < CHI2_2DF_999
    m = s.size
    assert ks_statistic(s.ravel(), speeds.astype(np.float32)) < KS_999 * np.sqrt((m + n) / (m * n))
    turning = c != 1  # jointly drawn: turns keep their slower speeds
    assert s[turning].mean() < 6.0 < s[~turning].mean()
    unlabelled = write_store(tmp_path / "web", 4, labelled=False)
    with pytest.raises(SelfdError, match="no labelled samples"):
        source_distribution(unlabelled)


def test_shared_backbone_queries_equal_full_forward_passes(teacher, frames, tmp_path):
    labels = label(teacher, frames, LabelerConfig(queries=4, seed=3), tmp_path / "pl", batch_size=3)
    assert len(labels) == 4 * len(frames)
    images = torch.from_numpy(frames.images(labels.frames)).permute(0, 3, 1, 2)
    with torch.no_grad():
        out = teacher(images, torch.from_numpy(labels.speeds), torch.from_numpy(labels.commands))
    np.testing.assert_allclose(labels.waypoints, out["waypoints"].numpy(), atol=1e-4)
    np.testing.assert_allclose(labels.sigma, torch.sigmoid(out["quality_logit"]).numpy(), atol=1e-5)
    assert np.array_equal(labels.frames, np.repeat(np.arange(len(frames)), 4))
    assert np.array_equal(labels.table["query"].to_numpy(), np.tile(np.arange(4), len(frames)))


def test_labels_are_deterministic_per_seed_and_round_trip(teacher, frames, tmp_path):
    cfg = LabelerConfig(queries=3, seed=5)
    a = label(teacher, frames, cfg, tmp_path / "a", teacher_key="t1")
    b = label(teacher, frames, cfg, tmp_path / "b", teacher_key="t1")
    other_batches = label(teacher, frames, cfg, tmp_path / "b4", batch_size=4)
    c = label(teacher, frames, replace(cfg, seed=6), tmp_path / "c")
    assert a.table.equals(b.table) and a.manifest["digest"] == b.manifest["digest"]
    assert np.array_equal(a.speeds, other_batches.speeds) and np.array_equal(a.commands, other_batches.commands)
    np.testing.assert_allclose(a.waypoints, other_batches.waypoints, atol=1e-4)  # batch-size float noise only
    assert not np.array_equal(a.speeds, c.speeds)
    m = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert m["teacher"] == "t1" and m["source"]["digest"] == frames.digest and m["kept_fraction"] == 1.0
    assert m["labeler"]["name"] == "whatif_uniform" and m["counts"]["labels"] == 30
    data = PseudoLabelDataset(frames, tmp_path / "a")
    item = data[7]
    assert torch.equal(item["image"], torch.from_numpy(frames.image(int(a.frames[7]))).permute(2, 0, 1))
    assert item["labelled"] and int(item["frame"]) == a.frames[7] and int(item["index"]) == 7
    torch.testing.assert_close(item["waypoints"], torch.from_numpy(a.waypoints[7]))
    batch = next(iter(DataLoader(data, batch_size=8)))
    assert batch["image"].dtype == torch.uint8 and batch["image"].shape == (8, 3, H, W)
    assert batch["speed"].dtype == torch.float32 and batch["command"].dtype == torch.int64
    other = write_store(tmp_path / "other", 11, labelled=False)  # other frames, other digest
    with pytest.raises(SelfdError, match="labels were made from store"):
        PseudoLabelDataset(other, tmp_path / "a")


def test_quality_filter_drops_exactly_the_low_sigma_labels(teacher, frames, tmp_path):
    cfg = LabelerConfig(queries=5, seed=1)
    full = label(teacher, frames, cfg, tmp_path / "all")
    threshold = float(np.quantile(full.sigma, 0.4))
    kept = label(teacher, frames, replace(cfg, quality_threshold=threshold), tmp_path / "kept")
    want = full.table[full.table["sigma"] >= threshold].reset_index(drop=True)
    assert kept.table.equals(want) and 0 < len(kept) < len(full)
    assert kept.manifest["kept_fraction"] == pytest.approx(len(want) / len(full))
    assert kept.manifest["counts"]["labels_before_filter"] == len(full)


def test_a_killed_label_write_leaves_nothing_complete(teacher, frames, tmp_path, monkeypatch):
    from selfd.data import pseudo

    def killed(*args, **kw):
        raise KeyboardInterrupt
    monkeypatch.setattr(pseudo, "_install", killed)
    with pytest.raises(KeyboardInterrupt):
        label(teacher, frames, LabelerConfig(queries=2), tmp_path / "pl")
    assert not (tmp_path / "pl").exists() and list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    done = label(teacher, frames, LabelerConfig(queries=2), tmp_path / "pl")
    raw = (done.path / LABELS).read_bytes()
    (done.path / LABELS).write_bytes(raw[: len(raw) // 2])  # a torn file, as after a hard kill
    assert not is_complete(done.path)
    with pytest.raises(SelfdError, match="labels.parquet"):
        PseudoLabels(done.path)
    with pytest.raises(SelfdError, match="already exists"):
        label(teacher, frames, LabelerConfig(queries=2), tmp_path / "pl")


def test_bad_labeler_configs_are_clear_errors(teacher, frames, tmp_path):
    with pytest.raises(SelfdError, match="unknown labeler 'dvo'"):
        label(teacher, frames, LabelerConfig(name="dvo"), tmp_path / "x")
    with pytest.raises(SelfdError, match="needs prior="):
        label(teacher, frames, LabelerConfig(name="whatif_prior"), tmp_path / "x")
    with pytest.raises(SelfdError, match="vo: quality_threshold 0.5 needs a teacher's sigma"):
        label(None, frames, LabelerConfig(name="vo", quality_threshold=0.5), tmp_path / "x")
    with pytest.raises(SelfdError, match="left no pseudo-labels"):
        label(teacher, frames, LabelerConfig(queries=1, quality_threshold=1.0), tmp_path / "x")
    small = build_planner(PlannerConfig(backbone="resnet18", image_size=(W, 32), hidden=8))
    with pytest.raises(SelfdError, match="frames are 64x36 but the planner takes 64x32"):
        label(small, frames, LabelerConfig(), tmp_path / "x")
    assert not (tmp_path / "x").exists()


@pytest.fixture(scope="module")
def video_frames(tmp_path_factory) -> Store:
    """A 5 s drive of the world as a video, and its frames at 2 fps as prepare(source=video) stores them."""
    root = tmp_path_factory.mktemp("video")
    view = setup_scene(SplitSpec("nuscenes_boston", "train", 1, (200, 112), 0), 0)
    writer = cv2.VideoWriter(str(root / "drive.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 10, (200, 112))
    for step in range(150, 200):
        writer.write(cv2.cvtColor(view.frame(step), cv2.COLOR_RGB2BGR))
    writer.release()
    with StoreWriter(root / "frames", source="video", config={"root": str(root)}, image_size=(W, H)) as w:
        for s in video_samples(root, image_size=(W, H), fps=2.0):
            w.add(s)
    return Store(root / "frames")


def test_no_whatif_queries_the_teacher_with_vo_speed_and_command(teacher, video_frames, tmp_path):
    vo = VOConfig(hfov_deg=64.0, camera_height=1.51)
    labels = label(teacher, video_frames, LabelerConfig(name="no_whatif", vo=vo), tmp_path / "pl")
    est = estimate_frames(video_frames, vo)
    assert len(labels) == len(video_frames) and np.array_equal(labels.frames, est.rows)
    np.testing.assert_array_equal(labels.speeds, est.speed)
    np.testing.assert_array_equal(labels.commands, est.command)
    assert labels.speeds.mean() > 3.0 and labels.manifest["counts"]["no_vo"] == 0


def test_vo_labeler_labels_with_the_vo_trajectory(video_frames, tmp_path):
    vo = VOConfig(hfov_deg=64.0, camera_height=1.51)
    labels = label(None, video_frames, LabelerConfig(name="vo", vo=vo), tmp_path / "pl")
    est = estimate_frames(video_frames, vo)
    keep = est.complete
    assert 0 < len(labels) == keep.sum() < len(video_frames)
    assert labels.manifest["counts"]["no_future"] == (~keep).sum()
    np.testing.assert_array_equal(labels.waypoints, est.waypoints[keep])
    np.testing.assert_array_equal(labels.commands, est.command[keep])
    assert np.isnan(labels.sigma).all()
    data = PseudoLabelDataset(video_frames, tmp_path / "pl")
    assert len(data) == len(labels) and data[0]["image"].shape == (3, H, W)


def test_labels_from_saved_vo_estimates_equal_labels_that_ran_vo(teacher, video_frames, tmp_path):
    """The odometry stage saves the estimates once for every VO labeler and seed
    (selfd/stages/odometry.py): labelling from them must be labelling that ran VO itself."""
    vo = VOConfig(hfov_deg=64.0, camera_height=1.51)
    estimate_frames(video_frames, vo).save(tmp_path / "est")
    saved = FrameEstimates.load(tmp_path / "est")
    for name, planner in (("no_whatif", teacher), ("vo", None)):
        cfg = LabelerConfig(name=name, vo=vo)
        ran = label(planner, video_frames, cfg, tmp_path / f"{name}-ran")
        given = label(planner, video_frames, cfg, tmp_path / f"{name}-given", vo=saved)
        assert ran.manifest["digest"] == given.manifest["digest"], name
    with pytest.raises(SelfdError, match="VO estimates of 3 frames for a store of"):
        label(None, video_frames, LabelerConfig(name="vo", vo=vo), tmp_path / "short",
              vo=FrameEstimates(*(getattr(saved, f)[:3] for f in saved.__dataclass_fields__)))
    with pytest.raises(SelfdError, match="not a VO estimate"):
        FrameEstimates.load(tmp_path / "absent")


def test_a_student_trains_on_pseudo_labels(teacher, frames, tmp_path):
    label(teacher, frames, LabelerConfig(queries=2), tmp_path / "pl")
    data = PseudoLabelDataset(frames, tmp_path / "pl")
    torch.manual_seed(1)
    student = build_planner(PlannerConfig(backbone="resnet18", image_size=(W, H), hidden=16))
    result = train(student, data, TrainConfig(epochs=1, batch_size=5, device="cpu", max_steps=2), tmp_path / "run")
    assert result.steps == 2 and np.isfinite(result.history[0]["plan_l1"])
