"""The stage cache: cache/<stage>/<key>/ holds a node's output once it is complete.

A node is computed in cache/<stage>/.tmp-<key>/ (a fixed name, so a resumable stage continues
a died attempt) while holding an exclusive fcntl lock on cache/<stage>/<key>.lock, so two
workers never compute one key. It is finished by writing manifest.json last (with the result's
digest and the runtime it ran with) and renaming the directory into place: an entry is
complete iff its manifest exists, and anything else is recomputed, never read. A complete entry
that appears under the key while it is computed (a cache copied in by hand, outside the lock) is
kept and the computed copy dropped; an incomplete one is an error that keeps the result. Every
start, hit and computation is appended to cache/stage_log.jsonl.

Temp dirs: a failed attempt removes its own, unless the stage is resumable and the attempt
left something to resume from (train's last.pt). A temp dir records its owner (pid, host) in
.owner.json; one whose key's lock is free has a dead owner (the kernel drops a dead process's
lock) and is swept whenever the cache next computes something; one holding resume state
stays for its key's next attempt (`selfd-cache gc` removes it once no table references the key).
"""
from __future__ import annotations

import dataclasses
import json
import os
import shutil
import socket
import time
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path

from selfd.errors import SelfdError
from selfd.process import locked, peak_memory_mb, reset_peak_memory
from selfd.stages.registry import MANIFEST, Node, Stage, StageContext, get_stage, stage_names

LOG = "stage_log.jsonl"
OWNER = ".owner.json"  # in a temp dir: the process computing it
TMP = ".tmp-"


def lock_path(entry: Path) -> Path:
    """The lock of an entry or of its temp dir: cache/<stage>/<key>.lock."""
    return entry.with_name(f"{entry.name.removeprefix(TMP)}.lock")


def holds_work(tmp: Path) -> bool:
    """Whether a temp dir holds what an attempt wrote (e.g. last.pt), not just its owner record."""
    return tmp.is_dir() and any(p.name != OWNER for p in tmp.iterdir())


def _write_json(path: Path, data: dict) -> None:
    with open(path, "w") as f:
        json.dump(data, f, indent=2, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())


def _runtime(ctx: StageContext) -> dict:
    """How the entry was computed, with the torch threads it used (CPU sums depend on them)."""
    import torch  # here, not at the top: a sweep with nothing to compute never loads it
    return dataclasses.asdict(ctx) | {"threads": ctx.threads or torch.get_num_threads()}


@contextmanager
def _threads(n: int | None):
    import torch
    before = torch.get_num_threads()
    torch.set_num_threads(n or before)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _write_manifest(folder: Path, node: Node, stage: Stage, ctx: StageContext, wall_s: float,
                    peak_mb: float | None) -> None:
    from selfd.core.device import cpu_model
    _write_json(folder / MANIFEST, {
        "stage": node.stage, "key": node.key, "version": stage.version, "label": node.label,
        "config": node.config, "inputs": node.inputs, "digest": stage.digest(folder),
        "digest_version": stage.digest_version,
        "runtime": _runtime(ctx), "wall_s": round(wall_s, 3), "peak_rss_mb": peak_mb,
        "host": socket.gethostname(), "cpu": cpu_model(), "pid": os.getpid(),
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds")})


def recorded_runtime(manifest: dict) -> StageContext:
    """The StageContext an entry was computed with (its fields this code still knows)."""
    known = {f.name for f in dataclasses.fields(StageContext)}
    return StageContext(**{k: v for k, v in manifest.get("runtime", {}).items() if k in known})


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
            with locked(self.path(node.ref).with_name(f"{node.key}.lock")):
                if not self.complete(node.ref):  # another worker may have finished it meanwhile
                    self._compute(node, ctx)
                    return False
        self.log(node, "hit")
        return True

    def inputs(self, node: Node) -> dict[str, Path]:
        """The output dirs of a node's inputs, each of which must be complete."""
        missing = [ref for ref in node.inputs.values() if not self.complete(ref)]
        if missing:
            raise SelfdError(f"{self.root}: input {missing[0]} of {node.label or node.ref} is not computed")
        return {name: self.path(ref) for name, ref in node.inputs.items()}

    def temp_dirs(self, stage: str) -> list[Path]:
        return sorted(p for p in (self.root / stage).glob(f"{TMP}*") if p.is_dir())

    def sweep_stale(self, but: Path | None = None) -> None:
        """Remove what died attempts left in every stage's folder (resume state stays)."""
        for tmp in (t for name in stage_names() for t in self.temp_dirs(name)):
            if tmp != but:
                self.remove(tmp, keep_resume=True)

    def remove(self, path: Path, keep_resume: bool = False, dry_run: bool = False) -> str:
        """Remove an entry or temp dir: "removed" (or would be, dry_run); "busy" when a live worker
        holds its key's lock; "resume" when keep_resume and it is a resumable stage's temp dir
        holding resume state."""
        with locked(lock_path(path), wait=False) as free:
            if not free:
                return "busy"
            if keep_resume and get_stage(path.parent.name).resumable and holds_work(path):
                return "resume"
            if not dry_run:
                shutil.rmtree(path, ignore_errors=True)
            return "removed"

    def _compute(self, node: Node, ctx: StageContext) -> None:
        stage = get_stage(node.stage)
        inputs = self.inputs(node)
        final = self.path(node.ref)
        tmp = final.with_name(f"{TMP}{node.key}")
        self.sweep_stale(but=tmp)
        if final.exists():  # no manifest: left by something that died; never read it
            shutil.rmtree(final)
        if tmp.exists() and not stage.resumable:
            shutil.rmtree(tmp)
        resumed = holds_work(tmp)  # what a died attempt left (e.g. last.pt)
        tmp.mkdir(parents=True, exist_ok=True)
        _write_json(tmp / OWNER, {"pid": os.getpid(), "host": socket.gethostname(), "started": time.time()})
        self.log(node, "started", resumed=resumed)
        reset_peak_memory()  # the stage's own peak, not an earlier stage's of this worker
        start = time.perf_counter()
        try:
            with _threads(ctx.threads):  # as recorded in the manifest, and as recompute() runs it
                stage.run(node.config, inputs, tmp, ctx)
            wall, peak = time.perf_counter() - start, peak_memory_mb()
            (tmp / OWNER).unlink()
            _write_manifest(tmp, node, stage, ctx, wall, peak)  # the result's digest may fail too
        except BaseException as e:  # a SIGKILL runs nothing here: the next start sweeps it
            if isinstance(e, Exception):
                self.log(node, "failed", error=str(e).splitlines()[0][:300] if str(e) else type(e).__name__)
            if not (stage.resumable and holds_work(tmp)):
                shutil.rmtree(tmp, ignore_errors=True)
            raise
        kept = {}
        try:
            os.rename(tmp, final)
        except OSError:  # an entry put there meanwhile outside the lock (a cache copied in): same key
            if not self.complete(node.ref):
                raise SelfdError(f"{final}: appeared, incomplete, while this key was computed; "
                                 f"the result is kept in {tmp}") from None
            shutil.rmtree(tmp, ignore_errors=True)  # the complete one there stays: readers may hold it
            kept = {"kept": "the entry already there"}
        self.log(node, "computed", wall_s=round(wall, 3), peak_rss_mb=peak, **kept)

    def recompute(self, entry: Path, out: Path, ctx: StageContext | None = None) -> tuple[str, str]:
        """Compute a complete entry again into `out` from its recorded config and inputs, with
        its recorded runtime unless `ctx` is given: (the entry's digest, the recomputed one)."""
        m = json.loads((entry / MANIFEST).read_text())
        node, stage = Node(m["stage"], m["config"], m["inputs"]), get_stage(m["stage"])
        if node.key != m["key"]:
            raise SelfdError(f"{entry}: made by {m['stage']} version {m['version']}, the code is at "
                             f"version {stage.version}; it can only be recomputed as key {node.key}")
        ctx = ctx or recorded_runtime(m)
        with _threads(ctx.threads):
            stage.run(node.config, self.inputs(node), out, ctx)
        return stage.digest(entry), stage.digest(out)
