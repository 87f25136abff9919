"""The training fast path (fused Adam, channels_last, host syncs every log_every steps) gives the
slow path's results up to floating-point noise; the GPU path's settings; deferred loss checks."""
from __future__ import annotations

import pytest
import torch
from test_train import ToyDataset, ToyPlanner, toy_config, toy_loss

from selfd.errors import SelfdError
from selfd.models import PlannerConfig, build_planner
from selfd.train.checkpoint import load_checkpoint
from selfd.train.loop import TrainConfig, _memory_format, train

SIZE = (64, 32)  # the smallest frames a ResNet planner takes without degenerate feature maps


def _planner_run(out_dir, **kw):
    torch.manual_seed(0)
    model = build_planner(PlannerConfig(kind="bev_multi", backbone="resnet18", image_size=SIZE))
    cfg = TrainConfig(epochs=2, batch_size=4, lr=1e-3, seed=1, device="cpu", **kw)
    return model, train(model, ToyDataset(n=8, size=SIZE), cfg, out_dir)


def _close(fast, slow, rel: float) -> None:
    """Per-epoch losses within `rel` (not weights: Adam turns rounding in a near-zero gradient
    into a whole lr-sized step of either sign, so single weights differ by ~lr, the losses not)."""
    (_, fast), (_, slow) = fast, slow
    assert [sorted(h) for h in fast.history] == [sorted(h) for h in slow.history]
    for f, s in zip(fast.history, slow.history):
        for k in s:
            assert f[k] == pytest.approx(s[k], rel=rel, abs=1e-6), k


def test_fast_path_matches_slow_path(tmp_path, one_thread):
    slow = _planner_run(tmp_path / "slow", fused_adam=False, log_every=1)
    _close(_planner_run(tmp_path / "fast", fused_adam=True, log_every=16), slow, rel=1e-5)
    # channels_last reorders the convolutions' sums; the quality BCE amplifies it most
    _close(_planner_run(tmp_path / "nhwc", channels_last=True), slow, rel=1e-2)


def test_gpu_path_settings():
    cuda, cpu = torch.device("cuda", 0), torch.device("cpu")
    assert _memory_format(TrainConfig(amp=True), cuda) == torch.channels_last  # bf16 on CUDA: NHWC
    assert _memory_format(TrainConfig(amp=True), cpu) == torch.contiguous_format  # amp is CUDA only
    assert _memory_format(TrainConfig(channels_last=True), cpu) == torch.channels_last


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no GPU")
def test_gpu_path_trains(tmp_path):
    torch.manual_seed(0)
    model = build_planner(PlannerConfig(kind="bev_multi", backbone="resnet18", image_size=SIZE))
    cfg = TrainConfig(epochs=1, batch_size=4, device="cuda", amp=True)
    res = train(model, ToyDataset(n=8, size=SIZE), cfg, tmp_path)
    assert res.steps == 2 and all(torch.isfinite(torch.tensor(list(h.values()))).all() for h in res.history)


def test_late_non_finite_loss_names_its_step_and_saves_no_nan(tmp_path):
    def nan_from_step_3(model, out, batch, cfg):
        loss, stats = toy_loss(model, out, batch, cfg)
        calls.append(1)
        if len(calls) >= 3:
            loss = loss * float("nan")
        return loss, {"loss": loss.detach()}

    calls: list[int] = []
    with pytest.raises(SelfdError, match="at step 3"):
        train(ToyPlanner(), ToyDataset(), toy_config(checkpoint_every_steps=2, log_every=16), tmp_path,
              nan_from_step_3)
    assert load_checkpoint(tmp_path / "last.pt")["step"] == 2
