"""prepare: one split of a world preset or a real dataset, as a prepared store in <out>/store."""
from __future__ import annotations

import dataclasses
from pathlib import Path

from selfd.data.prepare import PrepareArgs, prepare
from selfd.data.store import Store
from selfd.errors import SelfdError
from selfd.stages.registry import StageContext, stage

STORE = "store"
_RUNTIME = ("out", "workers", "overwrite")  # PrepareArgs fields that do not change the store


def prepare_args(config: dict, out: Path, workers: int = 1) -> PrepareArgs:
    known = {f.name for f in dataclasses.fields(PrepareArgs)} - set(_RUNTIME)
    unknown = sorted(set(config) - known)
    if unknown:
        raise SelfdError(f"prepare: unknown option(s) {unknown}; known: {sorted(known)}")
    values = dict(config)
    if "size" in values:
        values["size"] = tuple(values["size"])
    return PrepareArgs(**values, out=str(out), workers=workers)


def store_digest(output: Path) -> str:
    """The digest of a prepared store's content (its manifest also holds paths and a time)."""
    return open_store(output).digest


@stage("prepare", version="1", digest=store_digest)
def prepare_stage(config: dict, inputs: dict[str, Path], out: Path, ctx: StageContext) -> None:
    prepare(prepare_args(config, out / STORE, ctx.prepare_workers))


def open_store(output: Path) -> Store:
    """The store a prepare stage wrote into `output` (its cache entry)."""
    return Store(Path(output) / STORE)
