"""odometry: visual odometry of an unlabelled store's video, for the labelers that need it
(`needs_vo`: no_whatif's queries, vo's trajectories; paper Sec. 3.4, Table 2).

Its key holds only the frames and the VO settings, so one computation serves every labeler
and every seed that reads the same video the same way (a VO pass of the laptop web set is
~7 min on one core; each label stage ran its own before).

Config: {"vo": VOConfig fields, "command_threshold": metres, "video_root": folder or None} (a
LabelerConfig's VO settings). Input: "frames" (a prepare entry). Output: estimates/ (one .npy
per FrameEstimates array, selfd/vo/frames.py).
"""
from __future__ import annotations

from pathlib import Path

from selfd.labelers.config import LabelerConfig
from selfd.labelers.label import frame_estimates
from selfd.stages.prepare import open_store
from selfd.stages.registry import StageContext, stage
from selfd.vo.config import VOConfig

ESTIMATES = "estimates"  # the entry's FrameEstimates folder


@stage("odometry", version="1")
def odometry_stage(config: dict, inputs: dict[str, Path], out: Path, ctx: StageContext) -> None:
    cfg = LabelerConfig(vo=VOConfig(**config["vo"]), command_threshold=config["command_threshold"],
                        video_root=config["video_root"])
    frame_estimates(open_store(inputs["frames"]), cfg).save(out / ESTIMATES)
