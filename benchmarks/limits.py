"""Limits to measure against: this machine's fp32 GEMM peak and a planner's training FLOPs.

Both are measured in the same process as the step they judge, so the share of peak is a ratio
within one run (machines and contention differ between runs, not within one).
"""
from __future__ import annotations

import statistics
import time
from typing import Callable

import torch
from torch.utils.flop_counter import FlopCounterMode

GEMM_N = 2048


def interleaved(variants: dict[str, Callable[[], object]], rounds: int) -> dict[str, float]:
    """Median seconds of each variant's call, run A B C A B C ... so contention hits all alike.
    A call that returns a float times itself (seconds of the part that counts)."""
    times: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(rounds):
        for name, fn in variants.items():
            start = time.perf_counter()
            own = fn()
            times[name].append(own if isinstance(own, float) else time.perf_counter() - start)
    return {name: statistics.median(t) for name, t in times.items()}


def gemm_seconds(n: int = GEMM_N) -> Callable[[], None]:
    """A call of one n x n fp32 torch.mm (at torch's current thread count)."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b  # warm-up: allocation, thread pool
    return lambda: torch.mm(a, b)


def gemm_gflops(seconds: float, n: int = GEMM_N) -> float:
    return 2 * n ** 3 / seconds / 1e9


def training_flops(model, batch: dict) -> tuple[float, float]:
    """(backbone, heads) FLOPs per sample of forward + backward, by torch's flop counter."""
    b = batch["image"].shape[0]
    with FlopCounterMode(display=False) as total:
        out = model(batch["image"], batch["speed"], batch["command"])
        (out["waypoints"].sum() + out["quality_logit"].sum()).backward()
    with FlopCounterMode(display=False) as backbone:
        model.encode(batch["image"]).sum().backward()
    model.zero_grad(set_to_none=True)
    bb = backbone.get_total_flops() / b
    return bb, total.get_total_flops() / b - bb
