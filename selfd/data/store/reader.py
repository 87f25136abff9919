"""Reading a store: a complete store opens cheaply (its manifest, index and file sizes are
checked, no frame is read); frames are read on demand with pread from shards opened once per
process. Not memory-mapped: a mapped page a stage touched counts in its resident memory, so a
pre-training that visits every web frame would look as if it held the whole web set
(docs/ARCHITECTURE.md "The store").
"""
from __future__ import annotations

import json
import operator
import os
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from selfd.data.schema import META_COLUMNS, Sample
from selfd.data.store.format import (AGENTS, FORMAT, INDEX, MANIFEST, NF, SHARD_SUFFIX, ContentHash,
                                     column_dtypes, waypoint_columns)
from selfd.errors import SelfdError


def _manifest_problem(m) -> str | None:
    keys = {"format", "encoding", "image_size", "horizon", "shards", "agents", "counts", "digest"}
    if not isinstance(m, dict) or not keys <= set(m):
        return f"keys missing, need {sorted(keys)}"
    if m["format"] != FORMAT or m["encoding"] not in SHARD_SUFFIX:
        return f"not a {FORMAT} store"
    if not all(isinstance(s, dict) and {"file", "count", "bytes"} <= set(s) for s in m["shards"]):
        return "bad shard list"
    return None


def _read_manifest(path: Path) -> dict:
    if not path.is_dir():
        raise SelfdError(f"{path}: no prepared store here (directory missing)")
    file = path / MANIFEST
    if not file.is_file():
        raise SelfdError(f"{file}: missing, the store is incomplete")
    try:
        m = json.loads(file.read_text())
    except (ValueError, OSError) as e:
        raise SelfdError(f"{file}: corrupt manifest ({e.__class__.__name__})") from e
    problem = _manifest_problem(m)
    if problem:
        raise SelfdError(f"{file}: corrupt manifest ({problem})")
    return m


def _check_size(file: Path, expected: int) -> None:
    if not file.is_file():
        raise SelfdError(f"{file}: missing, the store is incomplete")
    size = file.stat().st_size
    if size != expected:
        raise SelfdError(f"{file}: truncated or corrupt ({size} bytes, expected {expected})")


def _check_agents(file: Path, total: int, horizon: int) -> None:
    """Check agents.npy's header and size without reading its data."""
    try:
        with open(file, "rb") as f:
            version = np.lib.format.read_magic(f)
            fmt = np.lib.format
            read = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
            shape, _, dtype = read(f)
            header = f.tell()
    except (OSError, ValueError) as e:
        raise SelfdError(f"{file}: missing or corrupt ({e.__class__.__name__}: {e})") from e
    if shape != (total, horizon, NF) or dtype != np.float32:
        raise SelfdError(f"{file}: holds {shape} {dtype}, expected ({total}, {horizon}, {NF}) float32")
    _check_size(file, header + total * horizon * NF * 4)


def _read_index(path: Path, m: dict) -> pd.DataFrame:
    file = path / INDEX
    try:
        index = pd.read_parquet(file)
    except Exception as e:  # pyarrow raises several types for a damaged file
        raise SelfdError(f"{file}: missing or unreadable ({e.__class__.__name__})") from e
    missing = set(column_dtypes(m["horizon"])) - set(index.columns)
    if missing or len(index) != m["counts"]["samples"]:
        raise SelfdError(f"{file}: {len(index)} rows, columns missing {sorted(missing)}; manifest "
                         f"says {m['counts']['samples']} samples")
    shard_bytes = np.array([s["bytes"] for s in m["shards"]] + [0], np.int64)
    shard = index["shard"].to_numpy()
    frames_ok = ((shard >= 0) & (shard < len(m["shards"])) & (index["offset"] >= 0)
                 & (index["offset"] + index["length"] <= shard_bytes[shard])).all()
    agents_ok = (index["agents_offset"] + index["agents_count"].clip(lower=0) <= m["agents"]).all()
    if not (frames_ok and agents_ok):
        raise SelfdError(f"{file}: offsets point outside the shards or agents.npy")
    return index


class Store:
    """A complete prepared store, opened cheaply; frames are read on demand, shards opened per process."""

    def __init__(self, path):
        self.path = Path(path)
        self.manifest = m = _read_manifest(self.path)
        self.digest: str = m["digest"]
        self.origin: dict | None = m.get("origin")  # None: written before origins were recorded
        self.encoding: str = m["encoding"]
        self.width, self.height = (int(v) for v in m["image_size"])
        self.horizon = int(m["horizon"])
        self._frame_bytes = self.width * self.height * 3
        for s in m["shards"]:
            if self.encoding == "raw" and s["bytes"] != s["count"] * self._frame_bytes:
                raise SelfdError(f"{self.path / MANIFEST}: corrupt manifest (shard {s['file']} size)")
            _check_size(self.path / s["file"], s["bytes"])
        _check_agents(self.path / AGENTS, m["agents"], self.horizon)
        self.index = ix = _read_index(self.path, m)
        self._n = len(ix)
        # Plain arrays and lists: per-sample access through pandas would be ~100x slower.
        self.speeds = ix["speed"].to_numpy(np.float32)
        self.commands = ix["command"].to_numpy(np.int64)
        self.labelled = ix["labelled"].to_numpy(bool)
        plans = ix[waypoint_columns(self.horizon)].to_numpy(np.float32)
        self.waypoints = plans.reshape(-1, self.horizon, 2)  # NaN where unlabelled
        for a in (self.speeds, self.commands, self.labelled, self.waypoints):
            a.flags.writeable = False
        self._meta = {c: ix[c].tolist() for c in META_COLUMNS}
        layout = ("shard", "offset", "length", "agents_offset", "agents_count")
        self._shard, self._offset, self._length, self._agents_offset, self._agents_count = (
            ix[c].to_numpy(np.int64) for c in layout)
        self._open: dict = {}  # agents.npy's memmap (small), and each shard's open file
        self._pid = None

    def __len__(self) -> int:
        return self._n

    def __repr__(self) -> str:
        return f"Store({str(self.path)!r}, {len(self)} samples, {self.encoding}, {self.digest[:12]})"

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_open": {}, "_pid": None}  # open files never cross processes

    def _opened(self, key):
        """A shard's open file (int) or the agents' memmap (None), opened once per process."""
        if self._pid != os.getpid():
            self._open, self._pid = {}, os.getpid()
        if key not in self._open:
            if key is None:
                self._open[key] = np.load(self.path / AGENTS, mmap_mode="r")
            else:  # unbuffered: pread goes straight to the page cache, nothing kept here
                self._open[key] = open(self.path / self.manifest["shards"][key]["file"], "rb", buffering=0)
        return self._open[key]

    def _position(self, i) -> int:
        i = operator.index(i)
        if not -self._n <= i < self._n:
            raise IndexError(f"{self.path}: sample {i} out of range ({self._n} samples)")
        return i % self._n

    def _frame(self, i: int, out: np.ndarray | None = None) -> np.ndarray:
        """The stored bytes of frame i, read into out (or a new array): H x W x 3 (raw) or the JPEG bytes."""
        if out is None:
            shape = (self.height, self.width, 3) if self.encoding == "raw" else (int(self._length[i]),)
            out = np.empty(shape, np.uint8)
        f = self._opened(int(self._shard[i]))
        if os.preadv(f.fileno(), [out], int(self._offset[i])) != out.nbytes:
            raise SelfdError(f"{f.name}: truncated (sample {i} reads past the end)")
        return out

    def image(self, i) -> np.ndarray:
        """Frame i as uint8 H x W x 3 RGB (a private copy)."""
        i = self._position(i)
        if self.encoding == "raw":
            return self._frame(i)
        bgr = cv2.imdecode(self._frame(i), cv2.IMREAD_COLOR)
        if bgr is None or bgr.shape != (self.height, self.width, 3):
            file = self.path / self.manifest["shards"][self._shard[i]]["file"]
            raise SelfdError(f"{file}: corrupt JPEG for sample {i}")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def images(self, indices) -> np.ndarray:
        """Frames as n x H x W x 3; a raw store's frames are read straight into the batch."""
        idx = np.array([self._position(i) for i in indices], np.int64)
        if self.encoding != "raw":
            return np.stack([self.image(i) for i in idx]) if len(idx) else self._no_images()
        out = self._no_images(len(idx))
        for row, i in zip(out, idx):
            self._frame(int(i), row)
        return out

    def _no_images(self, n: int = 0) -> np.ndarray:
        return np.empty((n, self.height, self.width, 3), np.uint8)

    def agents(self, i) -> np.ndarray | None:
        """Agents of sample i as float32 K x N x 5, or None when the source had none."""
        i = self._position(i)
        count, start = int(self._agents_count[i]), int(self._agents_offset[i])
        if count < 0:
            return None
        if count == 0:
            return np.zeros((self.horizon, 0, NF), np.float32)
        return np.ascontiguousarray(self._opened(None)[start:start + count].transpose(1, 0, 2))

    def __getitem__(self, i) -> Sample:
        i = self._position(i)
        waypoints = self.waypoints[i].copy() if self.labelled[i] else None
        return Sample(image=self.image(i), speed=float(self.speeds[i]), command=int(self.commands[i]),
                      waypoints=waypoints, meta={c: v[i] for c, v in self._meta.items()},
                      agents=self.agents(i))

    def verify(self) -> None:
        """Recompute the digest from every byte (slow); raise SelfdError if it differs."""
        h = ContentHash(self.encoding, self.width, self.height, self.horizon)
        for i in range(len(self)):
            h.add_frame(self._frame(i))
        agents = self._opened(None) if self.manifest["agents"] else np.zeros((0, self.horizon, NF))
        if h.finish(self.index, agents) != self.digest:
            raise SelfdError(f"{self.path}: content does not match the manifest's digest")


def is_complete(path) -> bool:
    """True when path holds a store whose files all match its manifest."""
    try:
        Store(path)
    except SelfdError:
        return False
    return True
