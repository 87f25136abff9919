"""Stages and nodes: what a stage is, and one content-addressed instance of it.

A stage is a named, versioned function (config, input directories, output directory, context).
A node is one call of a stage: its key hashes the stage's name and code version, its resolved
config and its inputs' keys, so equal work has equal keys wherever it comes from (a table,
a row, a single-run command) and changed work never reads an old result. A stage runs with
every global generator seeded from its config's seed, so a key also fixes its result.
"""
from __future__ import annotations

import hashlib
import importlib
import json
import random
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

from selfd.errors import SelfdError
from selfd.stages.versions import STAGE_VERSIONS

KEY_CHARS = 20  # hex digits of the sha256 kept in directory names (80 bits)


@dataclass(frozen=True)
class StageContext:
    """How stages run here; never part of a key (it does not change what a stage computes, only
    its floating-point order: a training's bits are the same at the same device and threads, and
    another thread count gives another, equally valid draw; the manifest records the runtime)."""

    device: str = "auto"
    prepare_workers: int = 2  # processes rendering a world split
    num_workers: int = 0  # DataLoader workers of training
    eval_batch_size: int = 64
    channels_last: bool = False
    threads: int | None = None  # torch threads in this process (None: torch's default)


StageFn = Callable[[dict, dict[str, Path], Path, StageContext], None]
DigestFn = Callable[[Path], str]
MANIFEST = "manifest.json"  # the cache's record of an entry (wall time, host): not its result


def files_digest(folder: Path) -> str:
    """sha256 of every file's relative path and bytes (the cache manifest aside): the default
    digest of a stage's result; stages whose files hold timings declare their own."""
    h = hashlib.sha256()
    folder = Path(folder)
    for path in sorted(p for p in folder.rglob("*") if p.is_file() and p != folder / MANIFEST):
        h.update(str(path.relative_to(folder)).encode() + b"\0")
        h.update(hashlib.sha256(path.read_bytes()).digest())
    return h.hexdigest()


@dataclass(frozen=True)
class Stage:
    name: str
    version: str  # bump when the stage's code computes something different
    fn: StageFn
    resumable: bool = False  # keep the temp dir of a died attempt (training resumes from last.pt)
    seed: str = "seed"  # dotted path of the config entry that seeds it (absent: 0)
    digest: DigestFn = files_digest  # content digest of an output dir: equal iff the same result
    digest_version: str = "1"  # bump when `digest` changes: older manifests' digests are then not compared

    def seed_of(self, config: dict) -> int:
        value = config
        for part in self.seed.split("."):
            if not isinstance(value, dict) or value.get(part) is None:
                return 0
            value = value[part]
        if isinstance(value, bool) or not isinstance(value, int):
            raise SelfdError(f"stage {self.name}: config {self.seed}={value!r} is not an integer seed")
        return value

    def run(self, config: dict, inputs: dict[str, Path], out: Path, ctx: StageContext) -> None:
        """Call the stage with every global generator seeded from its config first."""
        with seeded(self.seed_of(config)):
            self.fn(config, inputs, out, ctx)


STAGES: dict[str, Stage] = {}


def stage(name: str, version: str, resumable: bool = False, seed: str = "seed",
          digest: DigestFn = files_digest, digest_version: str = "1") -> Callable[[StageFn], StageFn]:
    """Register `fn(config, inputs, out, ctx)` as stage `name`; inputs maps name -> output dir.
    seed: where in the config its seed is; digest: what identifies its result (selfd-cache verify),
    digest_version: which digest function a manifest's digest was made by."""
    def register(fn: StageFn) -> StageFn:
        listed = STAGE_VERSIONS.get(name, (fn.__module__, version))
        if listed != (fn.__module__, version):
            raise SelfdError(f"stage {name!r}: {fn.__module__} declares version {version}, "
                             f"selfd/stages/versions.py {listed[0]} version {listed[1]}: make them agree")
        STAGES[name] = Stage(name, version, fn, resumable, seed, digest, digest_version)
        return fn
    return register


@contextmanager
def seeded(seed: int) -> Iterator[None]:
    """Every global generator a stage may draw from (python, numpy, torch on CPU and CUDA) set
    from `seed` before it builds anything (model init, samplers, workers' base seeds), so a key
    determines its result whatever ran before in the process; the caller's states come back after."""
    import numpy as np
    import torch
    cuda = torch.cuda.is_initialized()
    saved = (random.getstate(), np.random.get_state(), torch.get_rng_state(),
             torch.cuda.get_rng_state_all() if cuda else None)
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)  # also every CUDA device's generator (lazily when not started yet)
    try:
        yield
    finally:
        random.setstate(saved[0])
        np.random.set_state(saved[1])
        torch.set_rng_state(saved[2])
        if cuda:
            torch.cuda.set_rng_state_all(saved[3])


def stage_names() -> list[str]:
    """Every stage, listed or registered (a test's own), imported or not."""
    return sorted(set(STAGE_VERSIONS) | set(STAGES))


def get_stage(name: str) -> Stage:
    """The registered stage `name`, its module imported on first use (selfd/stages/versions.py)."""
    if name not in STAGES and name in STAGE_VERSIONS:
        importlib.import_module(STAGE_VERSIONS[name][0])
    if name not in STAGES:
        raise SelfdError(f"unknown stage {name!r}; known: {', '.join(stage_names())}")
    return STAGES[name]


def stage_version(name: str) -> str:
    """A stage's code version, without importing its module where versions.py lists it."""
    return STAGE_VERSIONS[name][1] if name in STAGE_VERSIONS else get_stage(name).version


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
        spec = {"stage": self.stage, "version": stage_version(self.stage),
                "config": self.config, "inputs": self.inputs}
        return hashlib.sha256(_canonical(spec).encode()).hexdigest()[:KEY_CHARS]

    @property
    def ref(self) -> str:
        return f"{self.stage}/{self.key}"

    def __hash__(self) -> int:
        return hash(self.ref)

    def __eq__(self, other) -> bool:
        return isinstance(other, Node) and self.ref == other.ref
