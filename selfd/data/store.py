"""The prepared-sample store: frame shards, index.parquet, agents.npy, manifest.json
(docs/ARCHITECTURE.md, Stores).

A store is written into a temporary sibling directory and renamed to its path only on a
clean close, so a directory at `path` whose files match its manifest is complete. The
temp dir's name holds the writer's pid and host: a writer removes the temp dirs of its target
left by dead writers (SIGKILL) of its host. The digest covers content only (frames, labels,
meta, agents), not layout, write time or `origin` (what the store was made from).
"""
from __future__ import annotations

import glob
import hashlib
import json
import operator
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
from selfd.data.schema import AGENT_FIELDS, COMMANDS, K, META_COLUMNS, Sample
from selfd.errors import SelfdError
from selfd.process import pid_alive

FORMAT = "selfd-store/1"
MANIFEST, INDEX, AGENTS = "manifest.json", "index.parquet", "agents.npy"
SHARD_SUFFIX = {"raw": ".u8", "jpeg": ".jpg.bin"}
META_TYPES = {"dataset": str, "split": str, "scene": str, "frame": int, "timestamp": float,
              "city": str, "time_of_day": str, "weather": str, "labelled": bool}
LAYOUT_COLUMNS = ("shard", "offset", "length", "agents_offset")  # where bytes live, not what they are
COUNTED = ("split", "time_of_day", "weather")
NF = len(AGENT_FIELDS)


def waypoint_columns(horizon: int) -> list[str]:
    """wp_x0, wp_y0, wp_x1, ... : a K x 2 plan flattened row-major (NaN when unlabelled)."""
    return [f"wp_{axis}{k}" for k in range(horizon) for axis in "xy"]


def column_dtypes(horizon: int) -> dict[str, object]:
    meta = {c: {str: object, int: "int64", float: "float64", bool: "bool"}[META_TYPES[c]]
            for c in META_COLUMNS}
    labels = {"speed": "float32", "command": "int8",
              **dict.fromkeys(waypoint_columns(horizon), "float32")}
    layout = {"shard": "int32", "offset": "int64", "length": "int64",
              "agents_offset": "int64", "agents_count": "int64"}  # agents_count -1: no agents known
    return {**meta, **labels, **layout}


class _ContentHash:
    """sha256 over the frame bytes (in sample order), the index's content columns and the agents."""

    def __init__(self, encoding: str, width: int, height: int, horizon: int):
        header = json.dumps({"encoding": encoding, "image_size": [width, height], "horizon": horizon})
        self._frames = hashlib.sha256(header.encode())

    def add_frame(self, data) -> None:
        view = memoryview(data)
        self._frames.update(view.nbytes.to_bytes(8, "little"))
        self._frames.update(view)

    def finish(self, index: pd.DataFrame, agents: np.ndarray) -> str:
        h = hashlib.sha256(self._frames.digest())
        for name in index.columns:
            if name in LAYOUT_COLUMNS:
                continue
            col = index[name]
            h.update(name.encode())
            if pd.api.types.is_numeric_dtype(col):
                h.update(str(col.dtype).encode() + np.ascontiguousarray(col.to_numpy()).tobytes())
            else:
                h.update(json.dumps(col.tolist()).encode())
        h.update(np.ascontiguousarray(agents, dtype=np.float32).tobytes())
        return h.hexdigest()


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
        self._hash = _ContentHash(encoding, self.width, self.height, self.horizon)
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
    """A complete prepared store, opened cheaply; frames are memory-mapped lazily per process."""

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
        self._maps: dict = {}
        self._pid = None

    def __len__(self) -> int:
        return self._n

    def __repr__(self) -> str:
        return f"Store({str(self.path)!r}, {len(self)} samples, {self.encoding}, {self.digest[:12]})"

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_maps": {}, "_pid": None}  # memmaps never cross processes

    def _mapped(self, key):
        """The memmap of a shard (int) or of the agents (None), opened once per process."""
        if self._pid != os.getpid():
            self._maps, self._pid = {}, os.getpid()
        if key not in self._maps:
            if key is None:
                self._maps[key] = np.load(self.path / AGENTS, mmap_mode="r")
            else:
                shard = self.manifest["shards"][key]
                shape = ((shard["count"], self.height, self.width, 3) if self.encoding == "raw"
                         else (shard["bytes"],))
                self._maps[key] = np.memmap(self.path / shard["file"], np.uint8, "r", shape=shape)
        return self._maps[key]

    def _position(self, i) -> int:
        i = operator.index(i)
        if not -self._n <= i < self._n:
            raise IndexError(f"{self.path}: sample {i} out of range ({self._n} samples)")
        return i % self._n

    def _frame(self, i: int) -> np.ndarray:
        """The stored bytes of frame i: an H x W x 3 view (raw) or the JPEG bytes."""
        mm = self._mapped(int(self._shard[i]))
        if self.encoding == "raw":
            return mm[self._offset[i] // self._frame_bytes]
        return mm[self._offset[i]:self._offset[i] + self._length[i]]

    def image(self, i) -> np.ndarray:
        """Frame i as uint8 H x W x 3 RGB (a private copy)."""
        i = self._position(i)
        if self.encoding == "raw":
            return np.array(self._frame(i))
        bgr = cv2.imdecode(self._frame(i), cv2.IMREAD_COLOR)
        if bgr is None or bgr.shape != (self.height, self.width, 3):
            file = self.path / self.manifest["shards"][self._shard[i]]["file"]
            raise SelfdError(f"{file}: corrupt JPEG for sample {i}")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def images(self, indices) -> np.ndarray:
        """Frames as n x H x W x 3; raw stores gather each shard with one fancy index."""
        idx = np.array([self._position(i) for i in indices], np.int64)
        if self.encoding != "raw":
            return np.stack([self.image(i) for i in idx]) if len(idx) else self._no_images()
        out = self._no_images(len(idx))
        shards, rows = self._shard[idx], self._offset[idx] // self._frame_bytes
        for s in np.unique(shards):
            sel = shards == s
            out[sel] = self._mapped(int(s))[rows[sel]]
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
        return np.ascontiguousarray(self._mapped(None)[start:start + count].transpose(1, 0, 2))

    def __getitem__(self, i) -> Sample:
        i = self._position(i)
        waypoints = self.waypoints[i].copy() if self.labelled[i] else None
        return Sample(image=self.image(i), speed=float(self.speeds[i]), command=int(self.commands[i]),
                      waypoints=waypoints, meta={c: v[i] for c, v in self._meta.items()},
                      agents=self.agents(i))

    def verify(self) -> None:
        """Recompute the digest from every byte (slow); raise SelfdError if it differs."""
        h = _ContentHash(self.encoding, self.width, self.height, self.horizon)
        for i in range(len(self)):
            h.add_frame(self._frame(i))
        agents = self._mapped(None) if self.manifest["agents"] else np.zeros((0, self.horizon, NF))
        if h.finish(self.index, agents) != self.digest:
            raise SelfdError(f"{self.path}: content does not match the manifest's digest")


def is_complete(path) -> bool:
    """True when path holds a store whose files all match its manifest."""
    try:
        Store(path)
    except SelfdError:
        return False
    return True
