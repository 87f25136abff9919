"""The torch device a process runs on, from the configs' one spelling ("cpu" | "cuda" | "auto"),
shared by training, labelling, prediction, the closed loop and the commands."""
from __future__ import annotations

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
