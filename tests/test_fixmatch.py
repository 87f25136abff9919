"""FixMatch for the planner: what feeds it (source + web only, never a target domain), the
batch mix, the confidence gate (zero loss when nothing is confident), and a run of the loop."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from selfd.data.schema import K, Sample
from selfd.data.store import Store, StoreWriter
from selfd.errors import SelfdError
from selfd.models import PlannerConfig, build_planner
from selfd.train.augment import AugmentConfig
from selfd.train.fixmatch import FixMatchConfig, FixMatchDataset, fixmatch_loss
from selfd.train.loop import TrainConfig, train
from selfd.train.losses import planner_loss

W, H = 64, 36


pytestmark = pytest.mark.usefixtures("one_thread")


def write_store(path: Path, n: int, dataset: str, labelled: bool) -> Store:
    rng = np.random.default_rng(len(dataset) * 100 + n)
    with StoreWriter(path, source="test", config={}, image_size=(W, H)) as w:
        for i in range(n):
            image = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
            wp = np.cumsum(np.full((K, 2), [2.0, 0.1]), 0).astype(np.float32) if labelled else None
            meta = dict(dataset=dataset, split="train", scene="s", frame=i, timestamp=float(i), city="c",
                        time_of_day="day", weather="clear", labelled=labelled)
            w.add(Sample(image, 4.0 if labelled else 0.0, i % 3, wp, meta))
    return Store(path)


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    root = tmp_path_factory.mktemp("fixmatch")
    return {"source": write_store(root / "boston", 6, "nuscenes_boston", True),
            "web": write_store(root / "web", 9, "web", False),
            "target": write_store(root / "singapore", 5, "nuscenes_singapore", True),
            "target_frames": write_store(root / "singapore_frames", 5, "nuscenes_singapore", False)}


class Gated(nn.Module):
    """A tiny planner whose quality logit is pinned (confident or not) and whose calls are counted."""

    def __init__(self, logit: float):
        super().__init__()
        torch.manual_seed(0)
        self.planner = build_planner(PlannerConfig(backbone="resnet18", image_size=(W, H), hidden=16))
        self.cfg, self.logit, self.batch_sizes = self.planner.cfg, logit, []

    def forward(self, image, speed, command):
        self.batch_sizes.append(len(image))
        out = self.planner(image, speed, command)
        return {**out, "quality_logit": out["quality_logit"] * 0 + self.logit}


def batch_of(data: FixMatchDataset, rows) -> dict:
    items = [data[j] for j in rows]
    return {k: torch.stack([it[k] for it in items]) for k in items[0]}


def test_an_epoch_holds_every_source_row_and_web_frame_at_the_ratio(stores):
    data = FixMatchDataset(stores["source"], stores["web"], FixMatchConfig(ratio=0.5, seed=1))
    assert data.labelled_slots == 18 and len(data) == 18 + 9  # ceil(9 / 0.5) source slots
    labelled = np.array([bool(data[j]["labelled"]) for j in range(len(data))])
    assert labelled[:18].all() and not labelled[18:].any()
    assert sorted(int(data[j]["index"]) for j in range(18, 27)) == list(range(9))
    speeds = data.speeds.numpy()
    assert ((0 <= speeds) & (speeds <= 12.0)).all() and set(data.commands.tolist()) <= {0, 1, 2}
    again = FixMatchDataset(stores["source"], stores["web"], FixMatchConfig(ratio=0.5, seed=1))
    assert torch.equal(again.speeds, data.speeds) and np.array_equal(again.web_rows, data.web_rows)


def test_only_source_and_web_frames_feed_it(stores, tmp_path, monkeypatch):
    for bad in (stores["target"], stores["target_frames"]):
        with pytest.raises(SelfdError, match="must be web video"):
            FixMatchDataset(stores["source"], bad, FixMatchConfig())
    with pytest.raises(SelfdError, match="must be a labelled store"):
        FixMatchDataset(stores["web"], stores["web"], FixMatchConfig())
    read: list[Path] = []
    original = Store.image
    monkeypatch.setattr(Store, "image", lambda self, i: read.append(self.path) or original(self, i))
    cfg = FixMatchConfig(ratio=1.0, threshold=0.0)
    data = FixMatchDataset(stores["source"], stores["web"], cfg)
    train_cfg = TrainConfig(epochs=1, batch_size=5, device="cpu", seed=0, augment=AugmentConfig(enabled=False))
    result = train(Gated(5.0), data, train_cfg, tmp_path, loss_fn=fixmatch_loss, loss_cfg=cfg)
    assert set(read) == {stores["source"].path, stores["web"].path}
    assert len(read) == result.steps * train_cfg.batch_size  # every item read came from those two
    assert result.history[0]["confident"] > 0 and result.history[0]["unsup_l1"] > 0


def test_nothing_confident_means_zero_unsupervised_loss(stores):
    cfg = FixMatchConfig(ratio=1.0, threshold=0.5)
    data = FixMatchDataset(stores["source"], stores["web"], cfg)
    batch = batch_of(data, [0, 1, 9, 10, 11])  # two source rows, three web frames
    model = Gated(-20.0)
    out = model(batch["image"], batch["speed"], batch["command"])
    loss, stats = fixmatch_loss(model, out, batch, cfg)
    supervised, _ = planner_loss(model, out, batch, cfg.supervised)
    assert stats["unsup_l1"] == 0.0 and stats["confident"] == 0.0
    assert torch.equal(loss, supervised) and model.batch_sizes == [5]  # no strong-view pass


def test_confident_web_frames_supervise_their_strong_view(stores):
    cfg = FixMatchConfig(ratio=1.0, threshold=0.5)
    data = FixMatchDataset(stores["source"], stores["web"], cfg)
    batch = batch_of(data, [0, 1, 9, 10, 11])
    model = Gated(20.0)
    out = model(batch["image"], batch["speed"], batch["command"])
    torch.manual_seed(0)
    loss, stats = fixmatch_loss(model, out, batch, cfg)
    assert stats["confident"] == 1.0 and stats["unsup_l1"] > 0
    assert model.batch_sizes == [5, 3]  # the strong view of the three web frames only
    supervised, _ = planner_loss(model, out, batch, cfg.supervised)
    assert loss.item() == pytest.approx(supervised.item() + cfg.weight * stats["unsup_l1"], rel=1e-6)
    labelled_only = batch_of(data, [0, 1, 2])
    out = model(labelled_only["image"], labelled_only["speed"], labelled_only["command"])
    assert fixmatch_loss(model, out, labelled_only, cfg)[1]["unsup_l1"] == 0.0
