"""Writing a store: samples are checked and appended to frame shards, then index, agents and
manifest are written and the temporary sibling directory is renamed to the store's path on a
clean close, so a directory at `path` whose files match its manifest is complete. The temp
dir's name holds the writer's pid and host: a writer removes the temp dirs of its target left by
dead writers (SIGKILL) of its host.
"""
from __future__ import annotations

import glob
import json
import os
import secrets
import shutil
import socket
import time
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

import selfd
from selfd.data.schema import COMMANDS, K, META_COLUMNS, Sample
from selfd.data.store.format import (AGENTS, COUNTED, FORMAT, INDEX, MANIFEST, META_TYPES, NF, SHARD_SUFFIX,
                                     ContentHash, column_dtypes, waypoint_columns)
from selfd.data.store.reader import is_complete
from selfd.errors import SelfdError
from selfd.process import pid_alive


def _fsync(path: Path) -> None:
    with open(path, "rb") as f:
        os.fsync(f.fileno())


def _check_target(path: Path, overwrite: bool) -> None:
    """Refuse to replace a complete store (unless overwrite) or anything that is not a store."""
    if not path.exists() or (path.is_dir() and not any(path.iterdir())):
        return
    if not is_complete(path):
        raise SelfdError(f"{path}: exists and is not a complete selfd store; remove it first")
    if not overwrite:
        raise SelfdError(f"{path}: a complete store already exists (pass overwrite=True to replace it)")


def _temp_name(path: Path) -> Path:
    return path.with_name(f"{path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}-{socket.gethostname()}")


def remove_stale_temps(path: Path) -> list[Path]:
    """Remove the temp dirs of `path` whose writer (on this host) is gone; returns them."""
    removed = []
    for tmp in path.parent.glob(f"{glob.escape(path.name)}.tmp-*"):
        pid, _, rest = tmp.name[len(path.name) + len(".tmp-"):].partition("-")
        host = rest.partition("-")[2]
        if pid.isdigit() and host in ("", socket.gethostname()) and not pid_alive(int(pid)) and tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
            removed.append(tmp)
    return removed


def _install(tmp: Path, path: Path, overwrite: bool) -> None:
    _check_target(path, overwrite)
    old = None
    if path.exists() and any(path.iterdir()):
        old = path.with_name(f"{path.name}.old-{os.getpid()}-{secrets.token_hex(4)}")
        os.rename(path, old)
    try:
        os.rename(tmp, path)
    except OSError as e:
        if old is not None:
            os.rename(old, path)
        raise SelfdError(f"{path}: could not move the finished store into place ({e.strerror})") from e
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


class StoreWriter:
    """Writes a store; use as a context manager. An exception in the block leaves nothing at path."""

    def __init__(self, path, *, source: str, config: dict, image_size: tuple[int, int],
                 encoding: str = "raw", jpeg_quality: int = 90, shard_size: int = 4096,
                 horizon: int = K, overwrite: bool = False, origin: dict | None = None):
        self.path = Path(path)
        if encoding not in SHARD_SUFFIX:
            raise SelfdError(f"{self.path}: unknown encoding {encoding!r} (raw or jpeg)")
        if shard_size < 1 or len(image_size) != 2 or min(image_size) < 1:
            raise SelfdError(f"{self.path}: bad image_size {image_size} or shard_size {shard_size}")
        try:
            json.dumps([config, origin])
        except TypeError as e:
            raise SelfdError(f"{self.path}: config is not JSON-serialisable ({e})") from e
        self.source, self.config, self.encoding, self.origin = source, config, encoding, origin
        self.width, self.height = int(image_size[0]), int(image_size[1])
        self.jpeg_quality, self.shard_size = int(jpeg_quality), int(shard_size)
        self.horizon = int(horizon)
        self.overwrite = overwrite
        _check_target(self.path, overwrite)
        remove_stale_temps(self.path)
        self._tmp = _temp_name(self.path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._tmp.mkdir()
        except OSError as e:
            raise SelfdError(f"{self.path}: cannot write here ({e.strerror})") from None
        self._dtypes = column_dtypes(self.horizon)
        self._cols: dict[str, list] = {c: [] for c in self._dtypes}
        self._agents: list[np.ndarray] = []
        self._n_agents = 0
        self._shards: list[dict] = []  # manifest entries: file, count, bytes
        self._file = None
        self._hash = ContentHash(encoding, self.width, self.height, self.horizon)
        self._done = False

    def __len__(self) -> int:
        return len(self._cols["shard"])

    def __enter__(self) -> StoreWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False

    def _fail(self, problem: str) -> SelfdError:
        return SelfdError(f"{self.path}: sample {len(self)}: {problem}")

    def _check_image(self, image) -> np.ndarray:
        image = np.asarray(image)
        if image.shape != (self.height, self.width, 3) or image.dtype != np.uint8:
            raise self._fail(f"image is {image.shape} {image.dtype}, expected "
                             f"({self.height}, {self.width}, 3) uint8 RGB")
        return np.ascontiguousarray(image)

    def _check_array(self, name: str, value, shape: tuple) -> np.ndarray | None:
        if value is None:
            return None
        a = np.asarray(value)
        fits = a.ndim == len(shape) and all(s is None or s == n for s, n in zip(shape, a.shape))
        if not fits or not np.issubdtype(a.dtype, np.floating):
            raise self._fail(f"{name} is {a.shape} {a.dtype}, expected {shape} float32 (None = any)")
        return a.astype(np.float32)

    def _label_row(self, sample: Sample, waypoints: np.ndarray | None) -> dict:
        meta = dict(sample.meta)
        unknown = set(meta) - set(META_COLUMNS)
        missing = set(META_COLUMNS) - set(meta) - {"labelled"}
        if unknown or missing:
            raise self._fail(f"meta keys unknown {sorted(unknown)} missing {sorted(missing)}")
        if bool(meta.get("labelled", waypoints is not None)) != (waypoints is not None):
            raise self._fail(f"meta labelled={meta['labelled']} but waypoints is "
                             f"{'None' if waypoints is None else 'given'}")
        meta["labelled"] = waypoints is not None
        if waypoints is not None and not np.isfinite(waypoints).all():
            raise self._fail("waypoints are not finite (use waypoints=None for unlabelled)")
        if not np.isfinite(sample.speed) or int(sample.command) not in range(len(COMMANDS)):
            raise self._fail(f"bad speed {sample.speed} or command {sample.command}")
        try:
            row = {c: META_TYPES[c](meta[c]) for c in META_COLUMNS}
        except (TypeError, ValueError) as e:
            raise self._fail(f"meta value of the wrong type ({e})") from e
        flat = np.full(2 * self.horizon, np.nan, np.float32) if waypoints is None else waypoints.ravel()
        row.update(zip(waypoint_columns(self.horizon), flat.tolist()))
        row.update(speed=float(sample.speed), command=int(sample.command))
        return row

    def _encode(self, image: np.ndarray) -> bytes | np.ndarray:
        if self.encoding == "raw":
            return image
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            raise self._fail("JPEG encoding failed")
        return buf.tobytes()

    def _finish_shard(self) -> None:
        if self._file is not None:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            self._file = None

    def _next_shard(self) -> None:
        self._finish_shard()
        name = f"frames-{len(self._shards):05d}{SHARD_SUFFIX[self.encoding]}"
        self._file = open(self._tmp / name, "wb")
        self._shards.append({"file": name, "count": 0, "bytes": 0})

    def add(self, sample: Sample) -> None:
        """Append one sample (checked against the store's image size and horizon)."""
        if self._done:
            raise SelfdError(f"{self.path}: the store writer is already closed")
        image = self._check_image(sample.image)
        waypoints = self._check_array("waypoints", sample.waypoints, (self.horizon, 2))
        agents = self._check_array("agents", sample.agents, (self.horizon, None, NF))
        row = self._label_row(sample, waypoints)
        data = self._encode(image)
        if self._file is None or self._shards[-1]["count"] == self.shard_size:
            self._next_shard()
        shard = self._shards[-1]
        size = memoryview(data).nbytes
        row.update(shard=len(self._shards) - 1, offset=shard["bytes"], length=size,
                   agents_offset=self._n_agents, agents_count=-1 if agents is None else agents.shape[1])
        self._file.write(memoryview(data))
        self._hash.add_frame(data)
        shard["count"] += 1
        shard["bytes"] += size
        if agents is not None:
            self._agents.append(agents.transpose(1, 0, 2))  # N x K x 5 rows of agents.npy
            self._n_agents += agents.shape[1]
        for c, v in row.items():
            self._cols[c].append(v)

    def _manifest(self, index: pd.DataFrame, digest: str) -> dict:
        counts = {"samples": len(index), "labelled": int(index["labelled"].sum())}
        for c in COUNTED:
            counts[c] = {str(k): int(v) for k, v in sorted(index[c].value_counts().items())}
        return {"format": FORMAT, "source": self.source, "origin": self.origin, "config": self.config,
                "image_size": [self.width, self.height], "encoding": self.encoding,
                "jpeg_quality": self.jpeg_quality if self.encoding == "jpeg" else None,
                "horizon": self.horizon, "shards": self._shards, "agents": self._n_agents,
                "counts": counts, "code_version": getattr(selfd, "__version__", "0"),
                "created_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "digest": digest}

    def close(self) -> None:
        """Write index, agents and manifest, then rename the temp dir to path."""
        if self._done:
            return
        try:
            self._finish_shard()
            index = pd.DataFrame({c: pd.Series(v, dtype=self._dtypes[c]) for c, v in self._cols.items()})
            agents = (np.concatenate(self._agents) if self._agents
                      else np.zeros((0, self.horizon, NF), np.float32))
            np.save(self._tmp / AGENTS, agents)
            index.to_parquet(self._tmp / INDEX, index=False)
            manifest = self._manifest(index, self._hash.finish(index, agents))
            (self._tmp / MANIFEST).write_text(json.dumps(manifest, indent=1))
            for name in (AGENTS, INDEX, MANIFEST):
                _fsync(self._tmp / name)
            _install(self._tmp, self.path, self.overwrite)
        except BaseException:
            self.abort()
            raise
        self._done = True

    def abort(self) -> None:
        """Drop everything written so far; nothing appears at path."""
        if self._file is not None:
            self._file.close()
            self._file = None
        shutil.rmtree(self._tmp, ignore_errors=True)
        self._done = True
