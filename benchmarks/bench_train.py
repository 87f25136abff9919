"""Training: our trainer vs a raw forward/backward loop on tensors already in memory.
(The what-if query cost is measured by bench_labelers.)"""
from __future__ import annotations

import os
import shutil
import tempfile
import time
from dataclasses import replace

import torch

from benchmarks.harness import Result
from selfd.data.dataset import SampleDataset
from selfd.data.prepare import PrepareArgs, prepare
from selfd.data.store import Store
from selfd.models import PlannerConfig, build_planner
from selfd.train.loop import TrainConfig, train
from selfd.train.losses import LossConfig, planner_loss

SIZE, BATCH, STEPS = (128, 72), 32, 12  # the laptop profile's model input


def model() -> torch.nn.Module:
    torch.manual_seed(0)
    return build_planner(PlannerConfig(kind="bev_multi", backbone="resnet18", image_size=SIZE))


def raw_rate(batch: dict) -> float:
    """Samples/s of forward + loss + backward + Adam on one batch already in memory."""
    net = model()
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    for i in range(STEPS + 2):
        if i == 2:
            start = time.perf_counter()
        out = net(batch["image"], batch["speed"], batch["command"])
        loss, _ = planner_loss(net, out, batch, LossConfig())
        opt.zero_grad()
        loss.backward()
        opt.step()
    return STEPS * BATCH / (time.perf_counter() - start)


def trainer_rate(dataset, out_dir: str) -> float:
    # num_workers=0 as in conf (runtime.num_workers): on 2 cores, loader processes would compete
    # with torch's threads, and a memmap store serves ~40K samples/s from the main process
    cfg = TrainConfig(epochs=1, batch_size=BATCH, num_workers=0, seed=0, device="cpu")
    train(model(), dataset, replace(cfg, max_steps=2), f"{out_dir}/warm")  # threads, page cache
    start = time.perf_counter()
    result = train(model(), dataset, replace(cfg, max_steps=STEPS), f"{out_dir}/run")
    return result.steps * BATCH / (time.perf_counter() - start)


def run() -> list[Result]:
    torch.set_num_threads(os.cpu_count() or 1)  # an earlier benchmark in this process may have lowered it
    tmp = tempfile.mkdtemp()
    try:
        prepare(PrepareArgs(source="nuscenes_boston", out=f"{tmp}/store", samples=BATCH * (STEPS + 2), size=SIZE))
        dataset = SampleDataset(Store(f"{tmp}/store"))
        batch = {k: torch.stack([dataset[i][k] for i in range(BATCH)]) for k in dataset[0]}
        raw, ours = raw_rate(batch), trainer_rate(dataset, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    threads = torch.get_num_threads()
    return [Result("trainer / raw step", ours / raw, "ratio", ">= 0.9",
                   f"resnet18 bev_multi {SIZE[0]}x{SIZE[1]}, batch {BATCH}, {threads} threads: "
                   f"{ours:.1f} vs {raw:.1f} samples/s")]
