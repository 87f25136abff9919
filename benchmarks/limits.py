"""Limits to measure against: this machine's fp32 peak and a planner's training FLOPs.

The peak is the higher of two dense kernels: a large torch.mm (MKL's sgemm) and a large 3x3
convolution (oneDNN's kernels, which the planner's convolutions run on). They can differ by
2.5x: on an AMD EPYC with AVX-512 (2026-12-24) MKL's sgemm ran 190 GFLOP/s on 2 cores and
oneDNN's convolution 500, so a share of the sgemm figure alone read 144 %.

Both are measured in the same process as the step they judge, so the share of peak is a ratio
within one run (machines and contention differ between runs, not within one).

A model's own ceiling: its convolutions alone, replayed on inputs of the shapes and layouts its
forward gave them. No change to the rest of a step (normalisation, activations, the optimiser)
can take the step's share of peak past theirs.
"""
from __future__ import annotations

import statistics
import time
from typing import Callable

import torch
from torch.utils.flop_counter import FlopCounterMode

GEMM_N = 2048
CONV = dict(batch=32, channels=512, side=16)  # 3x3, stride 1: 38.7 GFLOP a call, GEMM-bound in oneDNN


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


def conv_seconds(batch: int = CONV["batch"], channels: int = CONV["channels"],
                 side: int = CONV["side"]) -> Callable[[], None]:
    """A call of one channels_last fp32 3x3 convolution, `channels` in and out, on side x side maps."""
    x = torch.randn(batch, channels, side, side).contiguous(memory_format=torch.channels_last)
    w = torch.randn(channels, channels, 3, 3).contiguous(memory_format=torch.channels_last)
    conv = lambda: torch.nn.functional.conv2d(x, w, padding=1)  # noqa: E731
    conv()  # warm-up: oneDNN's kernel selection and JIT
    return conv


def conv_gflops(seconds: float, batch: int = CONV["batch"], channels: int = CONV["channels"],
                side: int = CONV["side"]) -> float:
    return 2 * batch * side * side * channels * channels * 9 / seconds / 1e9


def convolutions_alone(net: torch.nn.Module, *args) -> tuple[Callable[[], None], Callable[[], None], int]:
    """(forward, forward + backward, the latter's FLOPs) of every Conv2d and ConvTranspose2d that
    `net(*args)` runs, each on a copy of the input it got there (shape, layout, and whether it
    needed a gradient) and a random output gradient; weight gradients are cleared before each call
    so they are written, as after a step's zero_grad, not accumulated."""
    seen = []
    hooks = [m.register_forward_hook(lambda m, a, out: seen.append((m, a[0].detach().clone(), a[0].requires_grad)))
             for m in net.modules() if isinstance(m, (torch.nn.Conv2d, torch.nn.ConvTranspose2d))]
    try:
        net(*args)
    finally:
        for h in hooks:
            h.remove()
    convs = [(m, x.requires_grad_(grad)) for m, x, grad in seen]
    grads = [torch.randn_like(m(x)) for m, x in convs]

    def forward() -> None:
        for m, x in convs:
            m(x)

    def both() -> None:
        net.zero_grad(set_to_none=True)
        for (m, x), g in zip(convs, grads):
            x.grad = None
            m(x).backward(g)
    with FlopCounterMode(display=False) as counter:
        both()
    return forward, both, counter.get_total_flops()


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
