"""Housekeeping of the stage cache (selfd/stages/cache.py): sizes, pruning, recomputation.

Only folders named like a registered stage, and in them only entries and temp dirs named by a
key, are ever touched: a cache_dir pointed at the wrong folder removes nothing else.
"""
from __future__ import annotations

import re
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

from selfd.errors import SelfdError
from selfd.stages import MANIFEST, Cache, get_stage, stage_names
from selfd.stages.cache import TMP, recorded_runtime
from selfd.stages.registry import KEY_CHARS

_KEY = re.compile(rf"(?:{re.escape(TMP)})?[0-9a-f]{{{KEY_CHARS}}}")


def size_of(path: Path) -> int:
    """Bytes of the files under `path` (links not followed)."""
    if path.is_file():
        return path.lstat().st_size
    return sum(p.lstat().st_size for p in path.rglob("*") if p.is_file() and not p.is_symlink())


@dataclass
class StageUsage:
    stage: str
    entries: list[Path] = field(default_factory=list)  # complete
    other: list[Path] = field(default_factory=list)  # temp dirs and entries without a manifest
    bytes: int = 0


def keyed_dirs(cache: Cache) -> Iterator[tuple[str, Path]]:
    """(stage, path) of every entry and temp dir in the folders of registered stages."""
    for name in stage_names():
        folder = cache.root / name
        if folder.is_dir():
            yield from ((name, p) for p in sorted(folder.iterdir()) if p.is_dir() and _KEY.fullmatch(p.name))


def usage(cache: Cache) -> list[StageUsage]:
    """Per registered stage that has a folder in the cache: its entries, the rest, the bytes."""
    found = {name: StageUsage(name) for name in stage_names() if (cache.root / name).is_dir()}
    for name, path in keyed_dirs(cache):
        use = found[name]
        (use.entries if (path / MANIFEST).is_file() else use.other).append(path)
        use.bytes += size_of(path)
    return list(found.values())


@dataclass
class Removal:
    removed: list[tuple[Path, int]] = field(default_factory=list)  # (path, bytes)
    kept: int = 0  # referenced entries, and resume state of referenced keys
    busy: list[Path] = field(default_factory=list)  # a live worker holds their key


def gc(cache: Cache, referenced: set[str], dry_run: bool = False) -> Removal:
    """Remove every entry no ref in `referenced` names, incomplete entries, and temp dirs of dead
    owners (those of a referenced resumable key holding resume state stay: the next run resumes)."""
    result = Removal()
    for stage, path in keyed_dirs(cache):
        ref, temp = f"{stage}/{path.name.removeprefix(TMP)}", path.name.startswith(TMP)
        if ref in referenced and not temp and (path / MANIFEST).is_file():
            result.kept += 1
            continue
        size = size_of(path)
        status = cache.remove(path, keep_resume=ref in referenced and temp, dry_run=dry_run)
        if status == "removed":
            result.removed.append((path, size))
        elif status == "busy":
            result.busy.append(path)
        else:
            result.kept += 1
    return result


@dataclass
class Verdict:
    ref: str
    recorded: str | None  # the digest its manifest recorded (None: an entry from before digests)
    entry: str  # the entry's digest now
    recomputed: str
    wall_s: float
    changed: dict  # runtime fields recomputed other than recorded: name -> (recorded, used)

    @property
    def match(self) -> bool:
        return self.entry == self.recomputed and self.recorded in (None, self.entry)


def verify(cache: Cache, ref: str, **runtime) -> Verdict:
    """Recompute the entry `<stage>/<key prefix>` into a temp dir and compare the digests; it
    runs as recorded in its manifest, but for the StageContext fields given (not None)."""
    stage, sep, prefix = ref.strip("/").partition("/")
    if not sep or not prefix or stage not in stage_names():
        raise SelfdError(f"{ref!r}: expected <stage>/<key prefix> with a stage of {', '.join(stage_names())}")
    entry = cache.find(stage, prefix)
    manifest = cache.manifest(f"{stage}/{entry.name}")
    recorded = recorded_runtime(manifest)
    ctx = replace(recorded, **{k: v for k, v in runtime.items() if v is not None})
    changed = {k: (getattr(recorded, k), v) for k, v in runtime.items() if v not in (None, getattr(recorded, k))}
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix=f"selfd-verify-{stage}-") as out:
        digests = cache.recompute(entry, Path(out), ctx)
    # a digest made by an older digest function is not compared (as an entry from before digests)
    same_digest = manifest.get("digest_version", "1") == get_stage(stage).digest_version
    recorded_digest = manifest.get("digest") if same_digest else None
    return Verdict(f"{stage}/{entry.name}", recorded_digest, *digests, time.perf_counter() - start, changed)
