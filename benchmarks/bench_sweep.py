"""Sweep machinery: rerunning a finished table costs <= 5 % of its first run; +table=all
computes each distinct stage once.

Smoke profile, in one process (imports warm, so the figures are the sweep's own cost: config
composition, MLflow queries, the stage graph), each in a fresh temporary working directory.
"""
from __future__ import annotations

import os
import tempfile
from collections import Counter
from contextlib import contextmanager
from pathlib import Path

from benchmarks.harness import Result, wall
from selfd.stages import Cache
from selfd.sweep.cells import expand
from selfd.sweep.config import Composer
from selfd.sweep.run import Settings, ordered_nodes, run_sweep

SMOKE = ["profile=smoke", "runtime.prepare_workers=1", "runtime.threads=1"]


@contextmanager
def _fresh_dir():
    cwd = os.getcwd()
    with tempfile.TemporaryDirectory() as tmp:
        os.chdir(tmp)
        try:
            yield Path(tmp)
        finally:
            os.chdir(cwd)


def _sweep(overrides: list[str]):
    compose = Composer()
    result = run_sweep(expand(overrides, compose), Settings.from_config(compose(overrides)))
    if result.failed:
        raise RuntimeError(f"benchmark sweep failed: {result.failed[0]}")
    return result


def rerun_ratio() -> Result:
    overrides = ["+table=architecture", *SMOKE]
    with _fresh_dir():
        first = wall(lambda: _sweep(overrides))
        again = wall(lambda: _sweep(overrides))
    return Result("rerun of a finished smoke table", 100 * again / first, "% of first run", "<= 5",
                  f"architecture, smoke: first {first:.1f} s, rerun {again:.2f} s")


def table_all_sharing() -> list[Result]:
    overrides = ["+table=all", *SMOKE]
    with _fresh_dir() as tmp:
        cells = expand(overrides)
        _sweep(overrides)
        computed = Counter(e["key"] for e in Cache(tmp / "cache").events() if e["event"] == "computed")
    distinct = len(ordered_nodes(cells))
    per_table = sum(len(ordered_nodes([c for c in cells if c.table == t])) for t in {c.table for c in cells})
    return [Result("+table=all: computations of the most computed stage", max(computed.values()), "x", "<= 1",
                   f"{sum(computed.values())} computations of {len(computed)} stage keys"),
            Result("+table=all: distinct stages", distinct, "stages", "",
                   f"{per_table - distinct} stage(s) shared between tables (per-table total {per_table})")]


def run() -> list[Result]:
    return [rerun_ratio(), *table_all_sharing()]
