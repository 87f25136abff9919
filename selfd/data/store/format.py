"""What a store's files hold (docs/ARCHITECTURE.md, Stores): their names, the index columns and
their dtypes, and the content digest. The digest covers content only (frames, labels, meta,
agents), not layout, write time or `origin` (what the store was made from); the writer records
it and the reader can recompute it.
"""
from __future__ import annotations

import hashlib
import json

import numpy as np
import pandas as pd

from selfd.data.schema import AGENT_FIELDS, META_COLUMNS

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


class ContentHash:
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

