"""label: pseudo-labels of an unlabelled store by a teacher (or by VO), paper Sec. 3.4.

Config: {"labeler": LabelerConfig fields, `vo` nested}. Inputs: "frames" (a prepare entry of
unlabelled frames) and what the registered labeler declares it needs (selfd/labelers/registry.py):
"teacher" (a train entry) when it needs_teacher, "prior" (the labelled source's prepare entry)
when it needs_prior, "vo" (an odometry entry of the same frames, selfd/stages/odometry.py) when
it needs_vo. Output: labels/ (a pseudo-labelled set,
selfd/data/pseudo.py), metrics.json {"all": {kept_fraction, labels, frames, frames_per_s}}
and whatif.png (Fig. 3: a few frames with their queries' plans on BEV axes).
"""
from __future__ import annotations

import time
from pathlib import Path

from selfd.core.io import write_json
from selfd.data.pseudo import PseudoLabels
from selfd.labelers.figure import plot_whatif
from selfd.labelers.config import labeler_config
from selfd.labelers.label import label
from selfd.stages.files import FIGURE, METRICS
from selfd.stages.odometry import ESTIMATES
from selfd.stages.prepare import open_store
from selfd.stages.registry import StageContext, stage
from selfd.stages.train import LABELS, load_planner
from selfd.vo.frames import FrameEstimates


def labels_digest(folder: Path) -> str:
    """The digest of a label entry's result: its pseudo-label table (metrics.json holds a rate)."""
    return PseudoLabels(Path(folder) / LABELS).manifest["digest"]


@stage("label", version="1", seed="labeler.seed", digest=labels_digest)
def label_stage(config: dict, inputs: dict[str, Path], out: Path, ctx: StageContext) -> None:
    frames = open_store(inputs["frames"])
    teacher = load_planner(inputs["teacher"]) if "teacher" in inputs else None
    prior = open_store(inputs["prior"]) if "prior" in inputs else None
    vo = FrameEstimates.load(inputs["vo"] / ESTIMATES) if "vo" in inputs else None
    start = time.perf_counter()
    labels = label(teacher, frames, labeler_config(config["labeler"]), out / LABELS, ctx.eval_batch_size,
                   ctx.device, prior=prior, teacher_key=inputs["teacher"].name if teacher else "", vo=vo)
    seconds = time.perf_counter() - start
    write_json({"all": {"kept_fraction": labels.manifest["kept_fraction"], "labels": len(labels),
                        "frames": len(frames), "frames_per_s": len(frames) / max(seconds, 1e-9)}},
               out / METRICS)
    plot_whatif(frames, labels, out / FIGURE)
