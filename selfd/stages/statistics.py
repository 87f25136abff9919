"""statistics: scenes per condition in prepared stores (the paper's Table 7), and what a web
set holds.

Config: {"conditions": {name: "column==value"}}. Inputs: any number of prepare entries (e.g.
"train", "val"). Output: metrics.json, {"all": {"total_scenes": n, "<name>_scenes": n,
"<input>_frames": n, ...}}; a scene counts for a condition when any of its frames matches
(conditions are per scene). Web video carries no conditions ("unknown" in the index, as real
video would); for the embedded world's web clips they and the rig come from the truth files it
writes beside each video, which adds the rig's spread (fov_min/max, mount_min/max).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from selfd.core.io import write_json
from selfd.data.prepare import videos_folder
from selfd.errors import SelfdError
from selfd.stages.files import METRICS
from selfd.stages.prepare import open_store
from selfd.stages.registry import StageContext, stage
from selfd.world.webvideo import TRUTH_SUFFIX

SCENE = ["dataset", "split", "scene"]  # what tells one driving scene from another
CLIP_CONDITIONS = ("time_of_day", "weather", "handedness")  # a clip's, from its truth file
RIG = {"fov": "fov_deg", "mount": "mount_height"}  # metric prefix -> truth field
UNKNOWN = "unknown"  # what an adapter records where its source does not say


def scene_counts(index: pd.DataFrame, conditions: dict[str, str]) -> dict[str, int]:
    """Scenes in all and per condition. A condition these stores do not record is left out
    rather than counted as none: a clip column they lack (handedness, web clips only), or one
    that is "unknown" throughout (a folder of real video, Argoverse without its conditions file)."""
    counts = {"total_scenes": int(index.groupby(SCENE).ngroups)}
    for name, spec in conditions.items():
        column, sep, value = (s.strip() for s in spec.partition("=="))
        if column not in index.columns and column in CLIP_CONDITIONS:
            continue
        if not sep or column not in index.columns:
            raise SelfdError(f"condition {name!r}: {spec!r} is not column==value over {list(index.columns)}")
        if (index[column].astype(str) == UNKNOWN).all():
            continue
        hit = index[index[column].astype(str) == value]
        counts[f"{name}_scenes"] = int(hit.groupby(SCENE).ngroups)
    return counts


def clip_truth(store_path: Path) -> pd.DataFrame | None:
    """Per rendered web clip of a store (column `scene`, its video's name): its conditions and
    rig, from the truth files; None for a store of no rendered videos."""
    folder = videos_folder(store_path)
    rows = []
    for file in (sorted(folder.glob("*" + TRUTH_SUFFIX)) if folder.is_dir() else []):
        with np.load(file) as truth:
            rows.append({"scene": file.name[:-len(TRUTH_SUFFIX)] + ".mp4",
                         **{k: str(truth[k]) for k in CLIP_CONDITIONS},
                         **{k: float(truth[k]) for k in RIG.values()}})
    return pd.DataFrame(rows) if rows else None


def with_clip_truth(index: pd.DataFrame, truth: pd.DataFrame | None) -> pd.DataFrame:
    if truth is None:
        return index
    missing = sorted(set(index["scene"]) - set(truth["scene"]))
    if missing:
        raise SelfdError(f"web clip {missing[0]!r} has no {TRUTH_SUFFIX} beside its video")
    return index.drop(columns=[c for c in CLIP_CONDITIONS if c in index]).merge(truth, on="scene", how="left")


def rig_spread(index: pd.DataFrame) -> dict[str, float]:
    return {f"{name}_{end}": float(getattr(index[field], end)())
            for name, field in RIG.items() if field in index for end in ("min", "max")}


@stage("statistics", version="2")  # 2: web clips' conditions and rig, frames per input
def statistics_stage(config: dict, inputs: dict[str, Path], out: Path, ctx: StageContext) -> None:
    parts, frames = [], {}
    for name, path in sorted(inputs.items()):
        store = open_store(path)
        parts.append(with_clip_truth(store.index, clip_truth(store.path)))
        frames[f"{name}_frames"] = len(store)
    index = pd.concat(parts, ignore_index=True)
    write_json({"all": scene_counts(index, config["conditions"]) | frames | rig_spread(index)}, out / METRICS)
