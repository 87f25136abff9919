"""The torch device a process runs on, from the configs' one spelling ("cpu" | "cuda" | "auto"),
shared by training, labelling, prediction, the closed loop and the commands."""
from __future__ import annotations

import functools
import platform
from pathlib import Path

import torch

from selfd.errors import SelfdError


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """"cpu" | "cuda" | "auto" (CUDA when available) -> the torch.device this process uses."""
    if name not in ("cpu", "cuda", "auto"):
        raise SelfdError(f"unknown device {name!r} (expected cpu, cuda or auto)")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda":
        if not torch.cuda.is_available():
            raise SelfdError("device 'cuda' asked for, but torch sees no CUDA device")
        torch.cuda.set_device(local_rank)
        return torch.device("cuda", local_rank)
    return torch.device("cpu")


@functools.cache
def cpu_model() -> str:
    """The CPU's model name and the ISA torch's kernels use, e.g. "AMD EPYC (AVX512)": the same
    stage key trains other weights on another CPU (oneDNN picks other kernels), so the stage
    manifests record it."""
    name = platform.processor() or platform.machine() or "unknown"
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text(errors="replace").splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip() or name
                break
    return f"{name} ({torch.backends.cpu.get_cpu_capability()})"
