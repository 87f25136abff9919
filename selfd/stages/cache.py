"""The stage cache: cache/<stage>/<key>/ holds a node's output once it is complete.

A node is computed in cache/<stage>/.tmp-<key>/ (a fixed name, so a resumable stage continues
a died attempt) while holding an exclusive fcntl lock on cache/<stage>/<key>.lock, so two
workers never compute one key. It is finished by writing manifest.json last and renaming the
directory into place: an entry is complete iff its manifest exists, and anything else is
recomputed, never read. Every start, hit and computation is appended to cache/stage_log.jsonl.
"""
from __future__ import annotations

import fcntl
import json
import os
import shutil
import socket
import time
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path

from selfd.errors import SelfdError
from selfd.stages.registry import Node, StageContext, get_stage

MANIFEST = "manifest.json"
LOG = "stage_log.jsonl"


@contextmanager
def _locked(path: Path):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)  # blocks while another worker computes this key
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _write_manifest(folder: Path, node: Node, wall_s: float) -> None:
    manifest = {"stage": node.stage, "key": node.key, "version": get_stage(node.stage).version,
                "label": node.label, "config": node.config, "inputs": node.inputs,
                "wall_s": round(wall_s, 3), "host": socket.gethostname(), "pid": os.getpid(),
                "created": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    with open(folder / MANIFEST, "w") as f:
        json.dump(manifest, f, indent=2, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())


class Cache:
    def __init__(self, root: str | Path):
        self.root = Path(root)

    def path(self, ref: str) -> Path:
        return self.root / ref

    def complete(self, ref: str) -> bool:
        return (self.path(ref) / MANIFEST).is_file()

    def manifest(self, ref: str) -> dict:
        return json.loads((self.path(ref) / MANIFEST).read_text())

    def log(self, node: Node, event: str, **extra) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        line = json.dumps({"stage": node.stage, "key": node.key, "label": node.label, "event": event,
                           "pid": os.getpid(), "time": round(time.time(), 3), **extra})
        with open(self.root / LOG, "a") as f:  # one short O_APPEND write: lines never interleave
            f.write(line + "\n")

    def events(self) -> list[dict]:
        """Every line of the stage log, oldest first ([] before anything ran)."""
        file = self.root / LOG
        if not file.is_file():
            return []
        return [json.loads(line) for line in file.read_text().splitlines() if line.strip()]

    def find(self, stage: str, key_prefix: str) -> Path:
        """The complete entry of `stage` whose key starts with key_prefix."""
        found = sorted(p for p in (self.root / stage).glob(f"{key_prefix}*")
                       if p.is_dir() and (p / MANIFEST).is_file())
        if len(found) != 1:
            what = "no complete entry" if not found else f"{len(found)} entries"
            raise SelfdError(f"{self.root / stage}: {what} with key {key_prefix}...")
        return found[0]

    def ensure(self, node: Node, ctx: StageContext) -> bool:
        """Compute `node` unless its entry is complete; True when it was a cache hit."""
        if not self.complete(node.ref):
            with _locked(self.path(node.ref).with_name(f"{node.key}.lock")):
                if not self.complete(node.ref):  # another worker may have finished it meanwhile
                    self._compute(node, ctx)
                    return False
        self.log(node, "hit")
        return True

    def _input(self, node: Node, ref: str) -> Path:
        if not self.complete(ref):
            raise SelfdError(f"{self.root}: input {ref} of {node.label or node.ref} is not computed")
        return self.path(ref)

    def _compute(self, node: Node, ctx: StageContext) -> None:
        stage = get_stage(node.stage)
        inputs = {name: self._input(node, ref) for name, ref in node.inputs.items()}
        final = self.path(node.ref)
        tmp = final.with_name(f".tmp-{node.key}")
        if final.exists():  # no manifest: left by something that died; never read it
            shutil.rmtree(final)
        if tmp.exists() and not stage.resumable:
            shutil.rmtree(tmp)
        resumed = tmp.is_dir() and any(tmp.iterdir())  # what a died attempt left (e.g. last.pt)
        tmp.mkdir(parents=True, exist_ok=True)
        self.log(node, "started", resumed=resumed)
        start = time.perf_counter()
        try:
            stage.fn(node.config, inputs, tmp, ctx)
        except Exception as e:  # (a kill leaves tmp behind: a resumable stage continues from it)
            self.log(node, "failed", error=str(e).splitlines()[0][:300] if str(e) else type(e).__name__)
            if not stage.resumable:
                shutil.rmtree(tmp, ignore_errors=True)
            raise
        wall = time.perf_counter() - start
        _write_manifest(tmp, node, wall)
        os.rename(tmp, final)
        self.log(node, "computed", wall_s=round(wall, 3))
