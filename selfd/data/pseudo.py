"""Pseudo-labelled sets (docs/ARCHITECTURE.md, Stores): labels only, pointing at an unlabelled store's frames.

A set is a directory written under a temporary name and renamed when complete (as a store):
  labels.parquet  one row per pseudo-label: frame (row in the source store), query (0..S-1),
                  speed, command, wp_x0..wp_y{K-1} (K x 2, ego frame), sigma (teacher quality,
                  NaN for VO labels)
  manifest.json   format, labeler config, teacher key, source store path + digest + size,
                  horizon, counts, kept_fraction (share kept by the quality filter), digest
A directory whose manifest and labels agree is complete; anything else is not.
"""
from __future__ import annotations

import hashlib
import json
import os
import secrets
import shutil
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from torch.utils.data import Dataset

import selfd
from selfd.data.store import Store, _fsync, _install, waypoint_columns
from selfd.errors import SelfdError

FORMAT = "selfd-pseudo/1"
LABELS, MANIFEST = "labels.parquet", "manifest.json"


def label_dtypes(horizon: int) -> dict[str, str]:
    return {"frame": "int64", "query": "int32", "speed": "float32", "command": "int8",
            **dict.fromkeys(waypoint_columns(horizon), "float32"), "sigma": "float32"}


def label_table(frames, queries, speeds, commands, waypoints, sigma) -> pd.DataFrame:
    """The labels.parquet table from per-label arrays (waypoints n x K x 2)."""
    waypoints = np.asarray(waypoints, np.float32)
    horizon = waypoints.shape[1]
    flat = waypoints.reshape(len(waypoints), 2 * horizon)
    columns = {"frame": frames, "query": queries, "speed": speeds, "command": commands,
               **{c: flat[:, j] for j, c in enumerate(waypoint_columns(horizon))}, "sigma": sigma}
    return pd.DataFrame({c: np.asarray(v).astype(t) for (c, v), t in
                         zip(columns.items(), label_dtypes(horizon).values())})


def _digest(table: pd.DataFrame) -> str:
    h = hashlib.sha256()
    for name in table.columns:
        h.update(name.encode() + np.ascontiguousarray(table[name].to_numpy()).tobytes())
    return h.hexdigest()


def _check_table(path: Path, table: pd.DataFrame, frames: Store) -> None:
    f = table["frame"].to_numpy()
    wp = table[waypoint_columns(frames.horizon)].to_numpy()
    if len(f) and not (0 <= f.min() and f.max() < len(frames)):
        raise SelfdError(f"{path}: label frame rows outside the source store's 0..{len(frames) - 1}")
    if not (np.isfinite(wp).all() and np.isfinite(table["speed"]).all()):
        raise SelfdError(f"{path}: pseudo-labels with NaN or infinite waypoints or speeds")
    if not table["command"].isin([0, 1, 2]).all():
        raise SelfdError(f"{path}: pseudo-label commands must be 0, 1 or 2")


def write_pseudo_labels(path, table: pd.DataFrame, frames: Store, *, labeler: dict, teacher: str,
                        counts: dict) -> PseudoLabels:
    """Write a complete set at `path` (which must not hold one) atomically; returns it opened."""
    path = Path(path)
    if path.exists() and (not path.is_dir() or any(path.iterdir())):
        raise SelfdError(f"{path}: already exists; pseudo-labels are written to a new directory only")
    _check_table(path, table, frames)
    total = int(counts.get("labels_before_filter", len(table)))
    manifest = {"format": FORMAT, "labeler": labeler, "teacher": teacher,
                "source": {"path": str(frames.path), "digest": frames.digest, "samples": len(frames)},
                "horizon": frames.horizon, "counts": {**counts, "labels": len(table)},
                "kept_fraction": len(table) / total if total else 1.0, "digest": _digest(table),
                "code_version": getattr(selfd, "__version__", "0"),
                "created_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.mkdir()
        table.to_parquet(tmp / LABELS, index=False)
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1))
        for name in (LABELS, MANIFEST):
            _fsync(tmp / name)
        _install(tmp, path, overwrite=False)
    except OSError as e:
        raise SelfdError(f"{path}: cannot write pseudo-labels ({e.strerror or e})") from e
    finally:
        shutil.rmtree(tmp, ignore_errors=True)  # gone already when installed
    return PseudoLabels(path)


def _read_manifest(path: Path) -> dict:
    file = path / MANIFEST
    try:
        m = json.loads(file.read_text())
    except (OSError, ValueError) as e:
        raise SelfdError(f"{file}: missing or corrupt, the pseudo-labels are incomplete") from e
    if not isinstance(m, dict) or m.get("format") != FORMAT or not {"source", "counts", "horizon"} <= set(m):
        raise SelfdError(f"{file}: not a {FORMAT} manifest")
    return m


class PseudoLabels:
    """A complete pseudo-labelled set, read into arrays."""

    def __init__(self, path):
        self.path = Path(path)
        self.manifest = m = _read_manifest(self.path)
        self.horizon = int(m["horizon"])
        try:
            table = pd.read_parquet(self.path / LABELS)
        except Exception as e:  # pyarrow raises several types for a damaged file
            raise SelfdError(f"{self.path / LABELS}: missing or unreadable ({e.__class__.__name__})") from e
        missing = set(label_dtypes(self.horizon)) - set(table.columns)
        if missing or len(table) != m["counts"].get("labels") or _digest(table) != m.get("digest"):
            raise SelfdError(f"{self.path / LABELS}: does not match its manifest (columns missing "
                             f"{sorted(missing)}, {len(table)} rows); the set is incomplete or corrupt")
        self.table = table
        column = lambda name, dtype: np.array(table[name], dtype)
        self.frames, self.speeds = column("frame", np.int64), column("speed", np.float32)
        self.commands, self.sigma = column("command", np.int64), column("sigma", np.float32)
        self.waypoints = np.array(table[waypoint_columns(self.horizon)], np.float32).reshape(-1, self.horizon, 2)

    def __len__(self) -> int:
        return len(self.frames)

    def check_source(self, frames: Store) -> None:
        source = self.manifest["source"]
        if frames.digest != source["digest"]:
            raise SelfdError(f"{self.path}: labels were made from store {source['path']} (digest "
                             f"{source['digest'][:12]}), not from {frames.path} ({frames.digest[:12]})")


def is_complete(path) -> bool:
    try:
        PseudoLabels(path)
    except SelfdError:
        return False
    return True


class PseudoLabelDataset(Dataset):
    """Protocol items of a pseudo-labelled set: the frame's image from `frames`, the label's
    speed, command and waypoints, labelled=True, index = the label row, frame = the store row."""

    def __init__(self, frames: Store, labels_dir, transform: Callable[[dict], dict] | None = None):
        self.frames = frames
        self.labels = PseudoLabels(labels_dir)
        self.labels.check_source(frames)
        self.transform = transform
        lab = self.labels
        self._tensors = {"speed": torch.from_numpy(lab.speeds), "command": torch.from_numpy(lab.commands),
                         "waypoints": torch.from_numpy(lab.waypoints),
                         "labelled": torch.ones(len(lab), dtype=torch.bool),
                         "index": torch.arange(len(lab), dtype=torch.int64),
                         "frame": torch.from_numpy(lab.frames)}

    def __len__(self) -> int:
        return len(self.labels)

    def __getitem__(self, j: int) -> dict:
        image = self.frames.image(int(self.labels.frames[j]))
        item = {"image": torch.from_numpy(image).permute(2, 0, 1)}
        item.update((k, v[j].clone()) for k, v in self._tensors.items())
        return self.transform(item) if self.transform is not None else item
