"""label_error: how wrong a labeler's pseudo-labels are, against the embedded world's truth.

Ours (issue 27; no real dataset allows it): the web clips' truth files say what the expert drove
(selfd/labelers/truth.py). Inputs: "frames" (a prepare entry of rendered web clips) and either
"labels" (a label entry with one label per frame: no-what-if, VO, truth), each compared with its
frame's truth, or "teacher" (a train entry) for the what-if labelers, whose labels sit at sampled
queries with no truth: the teacher's plan at each frame's driven speed and command is what their
labels are at that query. Frames whose clip ends within the horizon have no truth and are left out.

Config: {"command_threshold", "fov_bins": [a, b], "mount_bins": [a, b]}. Output: metrics.json and
scenes.json as the evaluate stage's ({subset: {ade, fde, n, scenes}}, per clip), over all frames
and by condition: time of day, rain, traffic side, and the camera's horizontal FOV and mount
height in three bins each (from the clips' truth files).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from selfd.core.io import write_json
from selfd.core.tracks import Horizon
from selfd.data.pseudo import PseudoLabels
from selfd.data.store import Store, waypoint_columns
from selfd.errors import SelfdError
from selfd.evaluate.metrics import open_loop_tables
from selfd.labelers.label import teacher_labels
from selfd.labelers.truth import frame_truth
from selfd.stages.files import METRICS, SCENES
from selfd.stages.prepare import open_store
from selfd.stages.registry import StageContext, stage
from selfd.stages.statistics import RIG, clip_truth, with_clip_truth
from selfd.stages.train import LABELS, load_planner


def condition_masks(conditions: pd.DataFrame, fov_bins, mount_bins) -> dict[str, np.ndarray]:
    """{subset: mask} by time of day, rain, traffic side and rig bins, over rows with clip truth."""
    masks = {tod: (conditions["time_of_day"] == tod).to_numpy() for tod in ("day", "dusk", "night")}
    masks["rain"] = (conditions["weather"] == "rain").to_numpy()
    masks |= {f"{side}_hand": (conditions["handedness"] == side).to_numpy() for side in ("left", "right")}
    for name, edges, words in (("fov", fov_bins, ("narrow", "mid", "wide")),
                               ("mount", mount_bins, ("low", "mid", "high"))):
        which = np.digitize(conditions[RIG[name]].to_numpy(np.float64), edges)
        masks |= {f"{name}_{w}": which == i for i, w in enumerate(words)}
    return masks


def labelled_plans(labels: PseudoLabels, frames: Store) -> tuple[np.ndarray, np.ndarray]:
    """(store rows, plans K x 2) of a label set with one label per frame."""
    table = labels.table
    if table["frame"].duplicated().any():
        raise SelfdError(f"{labels.path}: several labels per frame (what-if queries): measure the teacher at "
                         "the driven query instead (input 'teacher')")
    plans = table[waypoint_columns(frames.horizon)].to_numpy(np.float32).reshape(-1, frames.horizon, 2)
    return table["frame"].to_numpy(np.int64), plans


@stage("label_error", version="1")
def label_error_stage(config: dict, inputs: dict[str, Path], out: Path, ctx: StageContext) -> None:
    frames = open_store(inputs["frames"])
    truth = frame_truth(frames, Horizon(frames.horizon, command_threshold=config["command_threshold"]))
    if "teacher" in inputs:
        rows = np.flatnonzero(truth.complete)
        plans, _ = teacher_labels(load_planner(inputs["teacher"]), frames, rows, truth.speed[rows, None],
                                  truth.command[rows, None], ctx.eval_batch_size, ctx.device)
        plans = plans[:, 0]
    else:
        rows, plans = labelled_plans(PseudoLabels(inputs["labels"] / LABELS), frames)
        keep = truth.complete[rows]
        rows, plans = rows[keep], plans[keep]
    if not len(rows):
        raise SelfdError(f"{frames.path}: no frame with both a label and a truth to compare")
    meta = with_clip_truth(frames.index, clip_truth(frames.path)).iloc[rows].reset_index(drop=True)
    subsets = condition_masks(meta, config["fov_bins"], config["mount_bins"])
    metrics, scenes = open_loop_tables(plans, truth.waypoints[rows], [None] * len(rows), meta, subsets)
    for summary in metrics.values():
        summary.pop("coll")  # no agent boxes: a label has no collision rate here
    write_json(metrics, out / METRICS)
    write_json(scenes, out / SCENES)
