"""GPU: the paper profile's training step (bev_multi, ResNet-34, 400 x 225, batch 96, bf16 autocast,
channels_last) as train() runs it vs its raw step, when torch sees a CUDA device; "no GPU" otherwise.
"""
from __future__ import annotations

import shutil
import tempfile

import torch

from benchmarks.harness import Result
from benchmarks.limits import interleaved
from selfd.models import PlannerConfig, build_planner
from selfd.train.loop import TrainConfig, train
from selfd.train.losses import LossConfig, planner_loss

SIZE, BATCH, STEPS, ROUNDS = (400, 225), 96, 10, 3  # the paper profile


def _model() -> torch.nn.Module:
    torch.manual_seed(0)
    return build_planner(PlannerConfig(kind="bev_multi", backbone="resnet34", image_size=SIZE))


def _batch(n: int) -> dict:
    g = torch.Generator().manual_seed(0)
    return {"image": torch.randint(0, 256, (n, 3, SIZE[1], SIZE[0]), generator=g, dtype=torch.uint8),
            "speed": torch.rand(n, generator=g) * 10, "command": torch.randint(0, 3, (n,), generator=g),
            "waypoints": torch.randn(n, 5, 2, generator=g) * 5, "labelled": torch.ones(n, dtype=torch.bool),
            "index": torch.arange(n)}


class _Batches(torch.utils.data.Dataset):
    def __init__(self, n: int):
        self.data = _batch(n)

    def __len__(self) -> int:
        return len(self.data["speed"])

    def __getitem__(self, i):
        return {k: v[i] for k, v in self.data.items()}


def _raw(batch: dict):
    net = _model().cuda().to(memory_format=torch.channels_last)
    opt = torch.optim.Adam(net.parameters(), 1e-3, fused=True)
    b = {k: v.cuda() for k, v in batch.items()}
    b["image"] = b["image"].contiguous(memory_format=torch.channels_last)

    def run() -> None:
        for _ in range(STEPS):
            with torch.autocast("cuda", dtype=torch.bfloat16):
                out = net(b["image"], b["speed"], b["command"])
                loss, _ = planner_loss(net, out, b, LossConfig())
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        torch.cuda.synchronize()
    run()
    return run


def _trainer(dataset, out: str):
    cfg = TrainConfig(epochs=1, batch_size=BATCH, device="cuda", amp=True, max_steps=STEPS)
    calls = iter(range(10 ** 6))
    run = lambda: train(_model(), dataset, cfg, f"{out}/run{next(calls)}")  # noqa: E731
    run()
    return run


def run() -> list[Result]:
    if not torch.cuda.is_available():
        print("  no GPU: the paper-profile step is measured only where torch sees a CUDA device")
        return [Result("paper-profile step on a GPU", float("nan"), "samples/s", note="no GPU: not measured")]
    tmp = tempfile.mkdtemp()
    try:
        t = interleaved({"raw": _raw(_batch(BATCH)), "trainer": _trainer(_Batches(BATCH * STEPS), tmp)}, ROUNDS)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    note = f"{torch.cuda.get_device_name()}, resnet34 bev_multi 400x225, batch {BATCH}, bf16, channels_last"
    return [Result("paper-profile raw step on a GPU", STEPS * BATCH / t["raw"], "samples/s", note=note),
            Result("paper-profile trainer / raw step on a GPU", t["raw"] / t["trainer"], "ratio", ">= 0.95",
                   f"train() incl. model build and checkpoints; {note}")]
