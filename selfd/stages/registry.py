"""Stages and nodes: what a stage is, and one content-addressed instance of it.

A stage is a named, versioned function (config, input directories, output directory, context).
A node is one call of a stage: its key hashes the stage's name and code version, its resolved
config and its inputs' keys, so equal work has equal keys wherever it comes from (a table,
a row, a single-run command) and changed work never reads an old result.
"""
from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

from selfd.errors import SelfdError

KEY_CHARS = 20  # hex digits of the sha256 kept in directory names (80 bits)


@dataclass(frozen=True)
class StageContext:
    """How stages run here; never part of a key (it does not change what they compute)."""

    device: str = "auto"
    prepare_workers: int = 2  # processes rendering a world split
    num_workers: int = 0  # DataLoader workers of training
    eval_batch_size: int = 64
    channels_last: bool = False
    threads: int | None = None  # torch threads in this process (None: torch's default)


StageFn = Callable[[dict, dict[str, Path], Path, StageContext], None]


@dataclass(frozen=True)
class Stage:
    name: str
    version: str  # bump when the stage's code computes something different
    fn: StageFn
    resumable: bool = False  # keep the temp dir of a died attempt (training resumes from last.pt)


STAGES: dict[str, Stage] = {}


def stage(name: str, version: str, resumable: bool = False) -> Callable[[StageFn], StageFn]:
    """Register `fn(config, inputs, out, ctx)` as stage `name`; inputs maps name -> output dir."""
    def register(fn: StageFn) -> StageFn:
        STAGES[name] = Stage(name, version, fn, resumable)
        return fn
    return register


def get_stage(name: str) -> Stage:
    if name not in STAGES:
        raise SelfdError(f"unknown stage {name!r}; known: {', '.join(sorted(STAGES))}")
    return STAGES[name]


def _canonical(obj) -> str:
    try:
        return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError) as e:
        raise SelfdError(f"stage config is not plain JSON data: {e}") from None


@dataclass(frozen=True)
class Node:
    """One stage call. inputs: input name -> ref ("<stage>/<key>") of the node it reads."""

    stage: str
    config: dict
    inputs: dict[str, str] = field(default_factory=dict)
    label: str = field(default="", compare=False)  # for progress and logs only

    @cached_property
    def key(self) -> str:
        spec = {"stage": self.stage, "version": get_stage(self.stage).version,
                "config": self.config, "inputs": self.inputs}
        return hashlib.sha256(_canonical(spec).encode()).hexdigest()[:KEY_CHARS]

    @property
    def ref(self) -> str:
        return f"{self.stage}/{self.key}"

    def __hash__(self) -> int:
        return hash(self.ref)

    def __eq__(self, other) -> bool:
        return isinstance(other, Node) and self.ref == other.ref
