"""Run stage nodes, and whole sweeps: skip finished cells, compute the distinct stages of the
rest once, log each cell.

The parent process owns MLflow: it creates the database and experiments before any worker
starts, and logs every cell (a child run of the table's sweep run) as soon as its last stage
is done, so a killed sweep keeps what finished. Workers only compute stages into the cache.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from selfd.stages import Cache, Node, StageContext
from selfd.sweep.cell_log import CellLogger
from selfd.sweep.cells import Cell
from selfd.sweep.executors import OnDone, make_executor, schedule


@dataclass
class Settings:
    """What the top-level config says about running (not about any cell)."""

    cache_dir: Path
    tracking_uri: str
    executor: dict
    ctx: StageContext = field(default_factory=StageContext)

    @classmethod
    def from_config(cls, cfg: dict) -> Settings:
        return cls(Path(cfg["cache_dir"]), cfg["tracking_uri"], cfg["executor"], StageContext(**cfg["runtime"]))


@dataclass
class StageCounts:
    stages: int = 0
    hits: int = 0
    computed: int = 0
    failures: list[tuple[Node, Exception]] = field(default_factory=list)


@dataclass
class SweepResult:
    cells: int = 0
    skipped: int = 0  # already FINISHED in MLflow
    ended: int = 0  # RUNNING runs of dead sweep processes, marked KILLED at the start
    counts: StageCounts = field(default_factory=StageCounts)
    logged: list[tuple[Cell, dict]] = field(default_factory=list)  # cells FINISHED now, with metrics
    failed: list[str] = field(default_factory=list)  # "<table> <run name>: <error>"
    wall_s: float = 0.0


def ordered_nodes(cells: list[Cell]) -> list[Node]:
    """The distinct nodes of `cells`, inputs before the nodes that read them, cell by cell."""
    by_ref = {n.ref: n for c in cells for n in c.plan.nodes.values()}
    order: dict[str, Node] = {}

    def visit(node: Node) -> None:
        for ref in node.inputs.values():
            if ref in by_ref and ref not in order:
                visit(by_ref[ref])
        order.setdefault(node.ref, node)

    for cell in cells:
        for node in cell.plan.nodes.values():
            visit(node)
    return list(order.values())


def run_nodes(nodes: list[Node], settings: Settings, on_done: OnDone | None = None,
              desc: str = "stages") -> StageCounts:
    """Compute `nodes` (dependency order) on the configured executor, with one progress bar."""
    cache = Cache(settings.cache_dir)
    counts = StageCounts(stages=len(nodes))
    executor = make_executor(settings.executor, cache, settings.ctx)
    with tqdm(total=len(nodes), desc=desc, unit="stage", dynamic_ncols=True) as bar:
        def report(node: Node, hit: bool, error: Exception | None) -> None:
            counts.hits += hit
            counts.computed += not hit and error is None
            if error is not None:
                counts.failures.append((node, error))
            bar.set_postfix(hits=counts.hits, computed=counts.computed, failed=len(counts.failures),
                            refresh=False)
            bar.update()
            if on_done is not None:
                on_done(node, hit, error)
        try:
            schedule(nodes, cache, executor, report)
        except BaseException:  # Ctrl-C, a tracking error: stop the workers, do not wait for them
            executor.close(abort=True)
            raise
        executor.close()
    return counts


def run_sweep(cells: list[Cell], settings: Settings, tracker_factory: Callable | None = None,
              name: str = "sweep") -> SweepResult:
    """Compute and log every cell not yet FINISHED in its table's experiment `selfd/<table>`."""
    start = time.perf_counter()
    if tracker_factory is None:
        from selfd.tracking import Tracker as tracker_factory
    trackers = {t: tracker_factory(settings.tracking_uri, f"selfd/{t}") for t in dict.fromkeys(c.table for c in cells)}
    ended = sum(tracker.end_dead_runs() for tracker in trackers.values())
    finished = {t: tracker.finished_cells() for t, tracker in trackers.items()}  # one query per table
    pending = [c for c in cells if c.key not in finished[c.table]]
    result = SweepResult(cells=len(cells), skipped=len(cells) - len(pending), ended=ended)
    if pending:
        tables = list(dict.fromkeys(c.table for c in pending))
        first = pending[0].config
        tags = {"profile": first["profile"]["name"], "data": first["data"]["family"],
                "executor": settings.executor["name"], "cells": str(len(pending))}
        parents = {t: trackers[t].start_sweep(name, tags | {"table": t}) for t in tables}
        logger = CellLogger(pending, trackers, parents, Cache(settings.cache_dir))
        status = "FAILED"
        try:
            result.counts = run_nodes(ordered_nodes(pending), settings, logger, desc=f"sweep {'+'.join(tables)}")
            status = "FAILED" if logger.failed else "FINISHED"
        except KeyboardInterrupt:
            status = "KILLED"
            raise
        finally:
            for t in tables:
                trackers[t].end_sweep(parents[t], status=status)
        result.logged, result.failed = logger.logged, logger.failed
    result.wall_s = time.perf_counter() - start
    return result
