"""Run exports: each FINISHED child run of a table as one file
reports/runs/<profile>/<table>/<run_id>.json (a record, selfd/tracking/reader.py), committed beside
the reports so that `make report` rebuilds the tables without the mlflow.db they came from.

A file per run, so that a table's seeds added over several sessions add files (each ~70 KB at
the laptop profile) instead of growing one file past what a repository should hold. Exporting
again rewrites only a run whose record changed (the database's copy wins; runs only in the
folder stay), so a rerun changes nothing. The older layout, one JSON line per run in
<table>.jsonl, is still read, and an export into its folder moves its runs into files.
"""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

from selfd.core.io import atomic_write
from selfd.errors import SelfdError
from selfd.tracking.reader import run_records, table_names

RUNS_DIR = "reports/runs"
ALL = "all"  # the subset of every scene of a target
_RUN_ID = re.compile(r"[\w-]+")  # MLflow's are 32 hex digits
_FIELDS = {"run_id": str, "tags": dict, "params": dict, "metrics": dict}


def export_path(root: str | Path, profile: str, table: str) -> Path:
    """The folder of a table's run files."""
    return Path(root) / profile / table


def legacy_path(root: str | Path, profile: str, table: str) -> Path:
    """The older layout's file: a JSON line per run."""
    return Path(root) / profile / f"{table}.jsonl"


def _order(record: dict):
    return record.get("start_time") or 0, record["run_id"]


def _pack_scenes(scenes: dict) -> dict:
    """A subset's per-scene values that equal the scene's under "all" (a scene is in one
    condition subset: all of them, in practice) are written as null: the file shrinks ~3x."""
    return {target: {subset: table if subset == ALL else
                     {scene: None if subsets.get(ALL, {}).get(scene) == v else v for scene, v in table.items()}
                     for subset, table in subsets.items()}
            for target, subsets in scenes.items()}


def _unpack_scenes(scenes: dict) -> dict:
    return {target: {subset: {scene: subsets[ALL][scene] if v is None else v for scene, v in table.items()}
                     for subset, table in subsets.items()}
            for target, subsets in scenes.items()}


def _line(record: dict) -> str:
    """One record as stable, compact JSON (JSON has no NaN: a subset without samples is left out)."""
    metrics = {k: v for k, v in record["metrics"].items() if math.isfinite(v)}
    packed = {"scenes": _pack_scenes(record["scenes"])} if record.get("scenes") else {}
    return json.dumps(record | {"metrics": metrics} | packed, sort_keys=True, allow_nan=False, separators=(",", ":"))


def _parse(path: Path, number: int, text: str) -> dict:
    try:
        record = json.loads(text)
    except ValueError as exc:
        raise SelfdError(f"{path}:{number}: not a JSON run record: {exc}") from None
    bad = [k for k, kind in _FIELDS.items() if not isinstance(record, dict) or not isinstance(record.get(k), kind)]
    if bad:
        raise SelfdError(f"{path}:{number}: run record without {', '.join(bad)}")
    try:
        return record | ({"scenes": _unpack_scenes(record["scenes"])} if record.get("scenes") else {})
    except (AttributeError, KeyError, TypeError) as exc:
        raise SelfdError(f"{path}:{number}: malformed scenes ({exc!r})") from None


def read_export(path: str | Path) -> list[dict]:
    """The records of one export: a table's folder of run files (in start order), a run file,
    or an older-layout .jsonl file (blank lines skipped)."""
    path = Path(path)
    if path.is_dir():
        return sorted((r for f in sorted(path.glob("*.json")) for r in read_export(f)), key=_order)
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise SelfdError(f"{path}: cannot read run export: {exc}") from None
    return [_parse(path, n, text) for n, text in enumerate(lines, 1) if text.strip()]


def _profile_records(root: Path, profile: str, table: str) -> list[dict]:
    """A profile's records of `table`, from both layouts (a run file wins over its old line)."""
    old, folder = legacy_path(root, profile, table), export_path(root, profile, table)
    return merge(*(read_export(p) if p.exists() else [] for p in (old, folder)))


def read_exports(root: str | Path, table: str) -> list[dict]:
    """The records of `table` in every profile's export under `root` (none when it is absent)."""
    root = Path(root)
    profiles = sorted({p.parent.name for p in [*root.glob(f"*/{table}/"), *root.glob(f"*/{table}.jsonl")]})
    return [r for profile in profiles for r in _profile_records(root, profile, table)]


def merge(old: list[dict], new: list[dict]) -> list[dict]:
    """Records by run_id, a `new` one replacing an `old` one, in start order."""
    merged = {r["run_id"]: r for r in old} | {r["run_id"]: r for r in new}
    return sorted(merged.values(), key=_order)


def write_export(path: Path, records: list[dict]) -> bool:
    """Write atomically; False (and the file untouched) when the content is already there."""
    text = "".join(_line(r) + "\n" for r in records)
    if path.is_file() and path.read_text() == text:
        return False
    with atomic_write(path) as f:
        f.write(text)
    return True


def write_runs(folder: Path, records: list[dict]) -> bool:
    """Each record to folder/<run_id>.json; False when every file already held its record."""
    if bad := [r["run_id"] for r in records if not _RUN_ID.fullmatch(r["run_id"])]:
        raise SelfdError(f"{folder}: run_id {bad[0]!r} cannot name a file (letters, digits, '-', '_' only)")
    return any([write_export(folder / f"{r['run_id']}.json", [r]) for r in records])


def check_folder(root: Path, option: str = "out") -> None:
    """A one-line error, before anything is written, when `root` or a folder above it is a file."""
    for folder in (root, *root.parents):
        if folder.exists() and not folder.is_dir():
            raise SelfdError(f"{option}={root}: {folder} is a file, expected a folder")


def export_runs(uri: str, root: str | Path, profile: str, tables: list[str] | None = None) -> list[tuple[Path, int]]:
    """Export the FINISHED runs of `profile` of each table (default: every selfd/ experiment at
    `uri`) to <root>/<profile>/<table>/; returns (folder, runs in it) per folder written."""
    root = Path(root)
    check_folder(root)
    known = table_names(uri)
    if unknown := sorted(set(tables or []) - set(known)):
        raise SelfdError(f"tables={','.join(unknown)}: no such experiment at {uri}; known: {', '.join(known) or 'none'}")
    written = []
    for table in tables or known:
        runs = [r for r in run_records(uri, table) if r["tags"].get("profile") == profile]
        if not runs:
            continue
        folder, old = export_path(root, profile, table), legacy_path(root, profile, table)
        records = merge(_profile_records(root, profile, table), runs)
        if write_runs(folder, records) or old.is_file():
            old.unlink(missing_ok=True)  # after its runs are files: a kill before loses nothing
            written.append((folder, len(records)))
    return written
