"""Logging cells as MLflow child runs, each as soon as the last of its stages is done."""
from __future__ import annotations

import json
import math
import tempfile
import time
from pathlib import Path

from selfd.errors import SelfdError
from selfd.labelers.registry import declared
from selfd.process import locked
from selfd.stages import METRICS, Cache, Node
from selfd.stages.files import FIGURE, SCENES
from selfd.sweep.cells import Cell
from selfd.sweep.executors import describe
from selfd.tracking.details import cell_curves, cell_datasets, cell_span, stage_runtime, stage_seconds


CELL_LOCKS = ".locks/cells"  # under the cache root: one lock per cell key, taken to log it


class CellFailed(SelfdError):
    """Raised inside a cell's run so the tracker marks it FAILED."""


def cell_metrics(cell: Cell, cache: Cache) -> dict[str, float]:
    """"<prefix>/<subset>/<metric>" from the metrics.json of the cell's metric stages
    (NaN / null, e.g. a condition subset with no samples, is left out)."""
    metrics = {}
    for prefix, nodes in cell.plan.metrics.items():
        for node in nodes if isinstance(nodes, list) else [nodes]:
            data = json.loads((cache.path(node.ref) / METRICS).read_text())
            for subset, values in data.items():
                metrics.update({f"{prefix}/{subset}/{name}": float(v) for name, v in values.items()
                                if v is not None and math.isfinite(float(v))})
    return metrics


def cell_scenes(cell: Cell, cache: Cache) -> dict:
    """{prefix: <subset>: <scene>: metrics} from the scenes.json of the cell's metric stages that
    write one (the evaluate stage), under the prefixes cell_metrics uses."""
    scenes = {}
    for prefix, nodes in cell.plan.metrics.items():
        for node in nodes if isinstance(nodes, list) else [nodes]:
            if (path := cache.path(node.ref) / SCENES).is_file():  # stages under one prefix: merged by subset
                for subset, table in json.loads(path.read_text()).items():
                    scenes.setdefault(prefix, {}).setdefault(subset, {}).update(table)
    return scenes


def _lookup(cfg: dict, dotted: str):
    for part in dotted.split("."):
        cfg = cfg[part]
    return cfg


def cell_tags(cell: Cell) -> dict[str, str]:
    """The cell's identity, stage keys and the table's `tags` (name -> dotted config key, e.g.
    hours: profile.web_hours); the tracker adds git_commit itself."""
    cfg = cell.config
    tags = {"table": cell.table, "row": cell.row, "seed": str(cell.seed), "profile": cfg["profile"]["name"],
            "data": cfg["data"]["family"], "cell_key": cell.key, "reference": str(cell.reference).lower()}
    tags |= {name: str(_lookup(cfg, key)) for name, key in (cfg["table"].get("tags") or {}).items()}
    return tags | {f"stage.{role}": node.key for role, node in cell.plan.nodes.items()}


def _belongs(node: Node, name: str) -> bool:
    """A label stage draws its figure for every labeler; only a what-if one's shows what-ifs."""
    return name != FIGURE or declared(node.config["labeler"]["name"]).whatifs


def sweep_config(cells: list[Cell]) -> dict:
    """A parent run's config: the resolved config its cells share (the table, the profile, how
    the sweep ran, ...: top-level keys equal in every cell), and each cell's key."""
    first = cells[0].config
    shared = {k: v for k, v in first.items() if all(c.config.get(k) == v for c in cells)}
    return shared | {"cells": {c.run_name: c.key for c in cells}}


def log_cell(tracker, parent: str, cell: Cell, cache: Cache, error: str | None,
             since: float = 0.0) -> dict | None:
    """One child run (params: the cell config): FINISHED with its metrics, or FAILED with `error`.
    Sweeps started together on one store may all reach a cell: under its lock in the cache the
    first logs it and the others find it FINISHED (None: not logged again), so each cell is
    FINISHED once."""
    if error:
        return _log_cell(tracker, parent, cell, cache, error, since)
    with locked(cache.root / CELL_LOCKS / f"{cell.key}.lock"):
        if tracker.finished_cell(cell.key):
            return None
        return _log_cell(tracker, parent, cell, cache, error, since)


def _log_cell(tracker, parent: str, cell: Cell, cache: Cache, error: str | None, since: float) -> dict:
    """The child run: its span is that of its stages computed since `since`; it holds their
    training curves, the datasets they read and the resolved config."""
    metrics, nodes = {}, cell.plan.nodes
    try:
        with tracker.cell(parent, cell.run_name, cell.identity, cell_tags(cell),
                          span=cell_span(nodes.values(), cache, since)) as run:
            run.log_config(cell.config)
            run.set_tags(stage_runtime(nodes.values(), cache))
            run.log_datasets(cell_datasets(nodes, cache))
            run.log_curves(cell_curves(nodes, cache))
            if error:
                raise CellFailed(error)
            metrics = cell_metrics(cell, cache)
            run.log_metrics(metrics | stage_seconds(nodes, cache))
            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / f"{cell.row.replace('/', '_')}-seed{cell.seed}-metrics.json"
                path.write_text(json.dumps(metrics, indent=2, sort_keys=True))
                run.log_artifact(str(path))
                if scenes := cell_scenes(cell, cache):  # per-scene values: the claims' intervals
                    (path := Path(tmp) / SCENES).write_text(json.dumps(scenes, sort_keys=True))
                    run.log_artifact(str(path))
            for node, name in cell.plan.artifacts:
                path = cache.path(node.ref) / name
                for file in (sorted(path.iterdir()) if path.is_dir() else [path]) if _belongs(node, name) else []:
                    run.log_artifact(str(file))  # a directory: each of its files
    except CellFailed:
        pass
    return metrics


class CellLogger:
    """Called with every finished node; logs a cell once all its nodes are done or one failed."""

    def __init__(self, cells: list[Cell], trackers: dict, parents: dict, cache: Cache):
        self.waiting = {id(c): {n.ref for n in c.plan.nodes.values()} for c in cells}
        self.readers: dict[str, list[Cell]] = {}
        for c in cells:
            for n in c.plan.nodes.values():
                self.readers.setdefault(n.ref, []).append(c)
        self.trackers, self.parents, self.cache = trackers, parents, cache
        self.since = time.time()  # stages done from now on are this sweep's work
        for table, parent in parents.items():
            trackers[table].run(parent).log_config(sweep_config([c for c in cells if c.table == table]))
        self.logged: list[tuple[Cell, dict]] = []  # FINISHED cells with their metrics
        self.failed: list[str] = []  # "<table> <run name>: <error>"
        self.skipped = 0  # cells another sweep on the store FINISHED meanwhile

    def __call__(self, node: Node, hit: bool, error: Exception | None) -> None:
        for cell in self.readers.get(node.ref, []):
            if id(cell) not in self.waiting:
                continue  # logged already (an earlier node failed)
            self.waiting[id(cell)].discard(node.ref)
            if error is None and self.waiting[id(cell)]:
                continue
            del self.waiting[id(cell)]
            message = describe(error) if error is not None else None
            metrics = log_cell(self.trackers[cell.table], self.parents[cell.table], cell, self.cache, message,
                               self.since)
            if message:
                self.failed.append(f"{cell.table} {cell.run_name}: {message}")
            elif metrics is None:
                self.skipped += 1
            else:
                self.logged.append((cell, metrics))
