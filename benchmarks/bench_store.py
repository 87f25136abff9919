"""Prepared store: random-access reads (Store and the torch Dataset), raw and JPEG shards."""
from __future__ import annotations

import shutil
import tempfile

import numpy as np

from benchmarks.harness import Result, rate
from selfd.data.dataset import SampleDataset
from selfd.data.prepare import PrepareArgs, prepare
from selfd.data.store import Store


def random_reads(get, n: int, seed: int = 0):
    order = np.random.default_rng(seed).permutation(n)
    pos = iter(range(10**9))

    def read() -> int:
        for _ in range(500):
            get(int(order[next(pos) % n]))
        return 500

    return rate(read)


def run() -> list[Result]:
    tmp = tempfile.mkdtemp()
    out = []
    try:
        for encoding in ("raw", "jpeg"):
            prepare(PrepareArgs(source="nuscenes_boston", out=f"{tmp}/{encoding}", samples=2000,
                                size=(200, 112), encoding=encoding))
            store = Store(f"{tmp}/{encoding}")
            target = ">= 5000" if encoding == "raw" else ""
            out.append(Result(f"Store[i] random, {encoding} 200x112", random_reads(store.__getitem__, len(store)),
                              "samples/s", target, "2000-sample store, page cache warm after the first pass"))
            dataset = SampleDataset(store)
            out.append(Result(f"SampleDataset[i] random, {encoding} 200x112",
                              random_reads(dataset.__getitem__, len(dataset)), "samples/s", target))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out
