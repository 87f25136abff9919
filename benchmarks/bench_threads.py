"""Thread layout of the laptop planner's training: one process on every core against one
single-threaded process per core (`executor=processes executor.threads_per_worker=1`, how the
tables run), as aggregate samples/s of the raw step (fused Adam + channels_last), in one run.

Each layout runs the same work in fresh spawned processes (no torch thread pool carried over),
started together behind a barrier; a figure is the median of ROUNDS.
"""
from __future__ import annotations

import os
import shutil
import statistics
import tempfile
import time
from multiprocessing import get_context

from benchmarks.bench_train import BATCH, LAPTOP, STEPS, _batch, _dataset, raw_steps
from benchmarks.harness import Result
from selfd.data.dataset import SampleDataset
from selfd.data.store import Store

ROUNDS, CALLS = 3, 6  # CALLS x STEPS timed steps per process and round, after a warm-up call


def _worker(threads: int, store: str, barrier, out) -> None:
    try:
        import torch
        torch.set_num_threads(threads)
        step = raw_steps(_batch(SampleDataset(Store(store))), fused=True, channels_last=True, **LAPTOP)
        for _ in range(ROUNDS):
            barrier.wait(timeout=600)
            start = time.perf_counter()
            for _ in range(CALLS):
                step()
            out.put(time.perf_counter() - start)
    except BaseException as exc:  # the parent must not wait on a dead worker
        barrier.abort()
        out.put(f"{type(exc).__name__}: {exc}")


def _layout(processes: int, threads: int, store: str) -> float:
    """Aggregate samples/s of `processes` processes of `threads` threads, median over rounds."""
    ctx = get_context("spawn")
    barrier, out = ctx.Barrier(processes), ctx.Queue()
    workers = [ctx.Process(target=_worker, args=(threads, store, barrier, out)) for _ in range(processes)]
    for w in workers:
        w.start()
    walls = []
    while len(walls) < ROUNDS * processes:
        if isinstance(got := out.get(timeout=600), str):
            raise RuntimeError(f"bench_threads worker failed: {got}")
        walls.append(got)
    for w in workers:
        w.join()
    per_round = [max(walls[i:i + processes]) for i in range(0, len(walls), processes)]  # slowest of each round
    return statistics.median(processes * CALLS * STEPS * BATCH / w for w in per_round)


def run() -> list[Result]:
    cores = os.cpu_count() or 1
    tmp = tempfile.mkdtemp()
    try:
        store = str(_dataset(tmp, LAPTOP["image_size"]).store.path)  # written once; the workers read it
        one = _layout(1, cores, store)
        single = _layout(1, 1, store)
        many = _layout(cores, 1, store)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    note = f"bev_multi {LAPTOP['backbone']} {LAPTOP['image_size'][0]}x{LAPTOP['image_size'][1]}, batch {BATCH}"
    return [Result(f"1 process x {cores} threads", one, "samples/s", note=note),
            Result("1 process x 1 thread", single, "samples/s", note=note),
            Result(f"{cores} processes x 1 thread", many, "samples/s", note=note + ", aggregate"),
            Result(f"{cores} x 1 thread / 1 x {cores} threads", many / one, "x", note=note),
            Result(f"{cores} threads / 1 thread, one process", one / single, "x", note=note)]
