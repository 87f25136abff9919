"""A benchmark reports rates or ratios measured in one run, never compared across machines."""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable


@dataclass
class Result:
    name: str
    value: float
    unit: str
    target: str = ""  # e.g. ">= 300": the design's target, shown beside the figure
    note: str = ""

    @property
    def meets(self) -> str:
        if not self.target:
            return ""
        op, bound = self.target.split()
        ok = self.value >= float(bound) if op == ">=" else self.value <= float(bound)
        return "yes" if ok else "no"


def rate(fn: Callable[[], int], min_seconds: float = 2.0, warmup: int = 1) -> float:
    """Items per second of `fn` (which returns how many items it processed), over >= min_seconds."""
    for _ in range(warmup):
        fn()
    n, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < min_seconds:
        n += fn()
    return n / elapsed


def wall(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start
