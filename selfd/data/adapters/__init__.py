"""Readers of real driving datasets' on-disk formats, each yielding `Sample`s.

Every adapter module has `iter_samples(root, *, split, image_size, k, dt, command_threshold,
...)`; nuscenes, argoverse and waymo also have a cheap `count(root, ...)`. Video yields
unlabelled samples and reports skipped files through a `video.VideoScan`.
"""
from __future__ import annotations

from types import ModuleType

from selfd.errors import SelfdError

NAMES = ("nuscenes", "argoverse", "waymo", "video")


def get_adapter(name: str) -> ModuleType:
    """The adapter module for a dataset name (imported on demand)."""
    if name not in NAMES:
        raise SelfdError(f"unknown dataset adapter {name!r} (one of {', '.join(NAMES)})")
    from importlib import import_module
    return import_module(f"selfd.data.adapters.{name}")
