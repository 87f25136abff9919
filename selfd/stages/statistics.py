"""statistics: scenes per condition in prepared stores (the paper's Table 7).

Config: {"conditions": {name: "column==value"}}. Inputs: any number of prepare entries (e.g.
"train", "val"). Output: metrics.json, {"all": {"total_scenes": n, "<name>_scenes": n, ...}};
a scene counts for a condition when any of its frames matches (conditions are per scene).
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from selfd.core.io import write_json
from selfd.errors import SelfdError
from selfd.stages.evaluate import METRICS
from selfd.stages.prepare import open_store
from selfd.stages.registry import StageContext, stage

SCENE = ["dataset", "split", "scene"]  # what tells one driving scene from another


def scene_counts(index: pd.DataFrame, conditions: dict[str, str]) -> dict[str, int]:
    counts = {"total_scenes": int(index.groupby(SCENE).ngroups)}
    for name, spec in conditions.items():
        column, sep, value = spec.partition("==")
        if not sep or column.strip() not in index.columns:
            raise SelfdError(f"condition {name!r}: {spec!r} is not column==value over {list(index.columns)}")
        hit = index[index[column.strip()].astype(str) == value.strip()]
        counts[f"{name}_scenes"] = int(hit.groupby(SCENE).ngroups)
    return counts


@stage("statistics", version="1")
def statistics_stage(config: dict, inputs: dict[str, Path], out: Path, ctx: StageContext) -> None:
    index = pd.concat([open_store(p).index for _, p in sorted(inputs.items())], ignore_index=True)
    write_json({"all": scene_counts(index, config["conditions"])}, out / METRICS)
