"""Executors: where stage nodes run. `local` (this process), `processes` (N local workers),
`slurm` (one submitit job per stage; cluster=local runs them as local subprocesses).

All three share one scheduler: it submits every node whose inputs are done (cache hits are
answered without a worker), in the given order, and reports each result as it arrives. The
workers share the cache; its per-key lock keeps two of them from computing one node.
"""
from __future__ import annotations

import signal
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import replace
from multiprocessing import get_context

from selfd.errors import SelfdError
from selfd.stages import Cache, Node, StageContext

OnDone = Callable[[Node, bool, Exception | None], None]  # (node, cache hit, error)


def run_node(node: Node, cache_root: str, ctx: StageContext) -> bool:
    """A worker's job: compute `node` through the cache; True when it was a hit."""
    if ctx.threads:
        import torch
        torch.set_num_threads(ctx.threads)
    return Cache(cache_root).ensure(node, ctx)


def _exit(signum, frame):
    raise SystemExit(128 + signum)


def _worker_signals() -> None:
    """In a worker: Ctrl-C reaches the whole process group, but only the parent handles it (it
    then terminates the workers), so no worker prints a KeyboardInterrupt traceback. SIGTERM
    unwinds the stage (its pools end, its temp dir stays for a resume) and the worker exits
    through Python, which frees what it made: killed outright, the semaphores of its progress
    bars stay behind and the parent's last line is a "leaked semaphore" warning."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _exit)


def run_job(node: Node, cache_root: str, ctx: StageContext) -> bool:
    """run_node in a submitit job. submitit ignores SIGTERM (to requeue on preemption); the
    fork pools of a stage inherit that and then never end on Pool.terminate(), so restore it:
    a job killed mid-stage resumes from the cache when the sweep is rerun."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    return run_node(node, cache_root, ctx)


class _Finished:
    """A call already made, shaped like a future (done / result)."""

    def __init__(self, fn, *args):
        self.value, self.error = None, None
        try:
            self.value = fn(*args)
        except Exception as e:  # KeyboardInterrupt is not caught: it stops the sweep
            self.error = e

    def done(self) -> bool:
        return True

    def result(self):
        if self.error is not None:
            raise self.error
        return self.value


class LocalExecutor:
    max_parallel, poll_s = 1, 0.0

    def __init__(self, cache: Cache, ctx: StageContext):
        self.cache, self.ctx = cache, ctx

    def submit(self, node: Node):
        return _Finished(run_node, node, str(self.cache.root), self.ctx)

    def close(self, abort: bool = False) -> None:
        """Wait for what runs; `abort` (Ctrl-C, an error): end it now instead."""


class ProcessesExecutor(LocalExecutor):
    poll_s = 0.05

    def __init__(self, cache: Cache, ctx: StageContext, workers: int, threads_per_worker: int | None):
        super().__init__(cache, replace(ctx, threads=threads_per_worker or ctx.threads))
        if workers < 1:
            raise SelfdError(f"executor=processes needs executor.workers >= 1, got {workers}")
        self.max_parallel = workers
        self.pool = self._new_pool()

    def _new_pool(self) -> ProcessPoolExecutor:
        # spawn: a forked copy of a process that already runs torch threads can deadlock
        return ProcessPoolExecutor(self.max_parallel, mp_context=get_context("spawn"), initializer=_worker_signals)

    def submit(self, node: Node):
        try:
            return self.pool.submit(run_node, node, str(self.cache.root), self.ctx)
        except BrokenProcessPool:  # a worker died (killed, out of memory): its nodes failed; go on
            self.pool.shutdown(wait=False, cancel_futures=True)
            self.pool = self._new_pool()
            return self.pool.submit(run_node, node, str(self.cache.root), self.ctx)

    def close(self, abort: bool = False) -> None:
        if abort:  # a stage killed mid-way leaves only its temp dir, which a rerun resumes or clears
            for process in list((self.pool._processes or {}).values()):  # no public way before 3.14
                process.terminate()
        self.pool.shutdown(wait=True, cancel_futures=True)


def _import_submitit():
    try:
        import submitit
    except ImportError:
        raise SelfdError("executor=slurm needs the submitit package: pip install submitit") from None
    return submitit


class SlurmExecutor(LocalExecutor):
    def __init__(self, cache: Cache, ctx: StageContext, cfg: dict):
        super().__init__(cache, ctx)
        submitit = _import_submitit()
        self.max_parallel, self.poll_s = int(cfg["max_parallel"]), float(cfg["poll_s"])
        self.executor = submitit.AutoExecutor(folder=cfg["folder"], cluster=cfg["cluster"])
        params = {"timeout_min": cfg["timeout_min"]}
        if self.executor.cluster == "slurm":
            params |= {"slurm_partition": cfg["partition"], "gpus_per_node": cfg["gpus_per_node"],
                       "cpus_per_task": cfg["cpus_per_task"], "mem_gb": cfg["mem_gb"],
                       "slurm_additional_parameters": dict(cfg["additional"])}
        self.executor.update_parameters(**{k: v for k, v in params.items() if v is not None})

    def submit(self, node: Node):
        self.executor.update_parameters(name=f"selfd-{node.stage}")
        return self.executor.submit(run_job, node, str(self.cache.root), self.ctx)


def make_executor(cfg: dict, cache: Cache, ctx: StageContext):
    name = cfg["name"]
    if name == "local":
        return LocalExecutor(cache, ctx)
    if name == "processes":
        return ProcessesExecutor(cache, ctx, int(cfg["workers"]), cfg.get("threads_per_worker"))
    if name == "slurm":
        return SlurmExecutor(cache, ctx, cfg)
    raise SelfdError(f"unknown executor {name!r}; known: local, processes, slurm")


def describe(error: Exception) -> str:
    """One line for an error from any executor (a submitit job's carries the remote traceback)."""
    lines = [line.strip() for line in str(error).strip().splitlines() if line.strip()]
    raised = [line for line in lines if ("Error: " in line or "Exception: " in line)
              and not line.startswith(("File ", "raise "))]
    return (raised[-1] if raised and len(lines) > 1 else lines[0] if lines else type(error).__name__)[:400]


def _wait(running: dict, poll_s: float) -> list[str]:
    while running:
        finished = [ref for ref, (_, handle) in running.items() if handle.done()]
        if finished:
            return finished
        time.sleep(poll_s)
    return []


def schedule(nodes: list[Node], cache: Cache, executor, on_done: OnDone) -> None:
    """Run `nodes` (in dependency order) on `executor`; report every one through on_done.
    A node whose input failed fails without running; inputs outside `nodes` must be cached."""
    graph = {n.ref for n in nodes}
    waiting, running = list(nodes), {}
    done, failed = set(), set()
    while waiting or running:
        for node in list(waiting):
            deps = [r for r in node.inputs.values() if r in graph]
            if any(r in failed for r in deps):
                waiting.remove(node)
                failed.add(node.ref)
                on_done(node, False, SelfdError(f"{node.label}: not run, an input stage failed"))
            elif len(running) < executor.max_parallel and all(r in done for r in deps):
                waiting.remove(node)
                if cache.complete(node.ref):
                    cache.log(node, "hit")
                    done.add(node.ref)
                    on_done(node, True, None)
                else:
                    running[node.ref] = (node, executor.submit(node))
        for ref in _wait(running, executor.poll_s):
            node, handle = running.pop(ref)
            try:
                hit = bool(handle.result())
            except Exception as e:
                failed.add(ref)
                on_done(node, False, e)
            else:
                done.add(ref)
                on_done(node, hit, None)
