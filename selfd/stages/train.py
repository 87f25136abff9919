"""train: a planner trained on a prepared store (optionally starting from another's weights).

Config: {"planner": PlannerConfig fields, with `camera` the world preset whose camera the cil
baseline projects with (None otherwise); "train": TrainConfig fields that change the result;
"loss": LossConfig fields}. Inputs: "data" (a prepare entry), optional "init" (a train entry).
Output: model.pt, planner.json (what load_planner needs), history.json. The stage is resumable:
a died attempt left last.pt in the temp dir and train() continues from it.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from selfd.data.dataset import SampleDataset
from selfd.errors import SelfdError
from selfd.models import Planner, PlannerConfig, build_planner
from selfd.stages.prepare import open_store
from selfd.stages.registry import StageContext, stage
from selfd.train.augment import AugmentConfig
from selfd.train.checkpoint import load_model_weights
from selfd.train.loop import FINAL, LAST, TrainConfig, train
from selfd.train.losses import LossConfig, planner_loss
from selfd.world.presets import get_preset

PLANNER = "planner.json"
HISTORY = "history.json"


def planner_config(d: dict) -> PlannerConfig:
    values = dict(d)
    size = tuple(values.pop("image_size"))
    camera = values.pop("camera", None)
    cam = get_preset(camera).rig.sample(np.random.default_rng(0), *size) if camera else None
    return PlannerConfig(**values, image_size=size, camera=cam)


def train_config(d: dict, ctx: StageContext) -> TrainConfig:
    values = dict(d)
    augment = AugmentConfig(**values.pop("augment", {}))
    return TrainConfig(**values, augment=augment, device=ctx.device, num_workers=ctx.num_workers,
                       channels_last=ctx.channels_last)


def load_planner(folder: str | Path) -> Planner:
    """The trained planner in `folder` (a train entry, or any folder with model.pt + planner.json)."""
    folder = Path(folder)
    if not (folder / PLANNER).is_file():
        raise SelfdError(f"{folder / PLANNER}: missing (a trained planner's folder holds {FINAL} and {PLANNER})")
    model = build_planner(planner_config(json.loads((folder / PLANNER).read_text())))
    load_model_weights(model, folder / FINAL)
    return model


@stage("train", version="1", resumable=True)
def train_stage(config: dict, inputs: dict[str, Path], out: Path, ctx: StageContext) -> None:
    store = open_store(inputs["data"])
    pcfg = planner_config(config["planner"])
    if (store.width, store.height) != tuple(pcfg.image_size):
        raise SelfdError(f"{store.path}: frames are {store.width}x{store.height} but the planner "
                         f"takes {pcfg.image_size[0]}x{pcfg.image_size[1]}")
    rows = np.flatnonzero(store.labelled)
    if not len(rows):
        raise SelfdError(f"{store.path}: no labelled samples to train on")
    init = inputs["init"] / FINAL if "init" in inputs else None
    result = train(build_planner(pcfg), SampleDataset(store, rows), train_config(config["train"], ctx), out,
                   planner_loss, LossConfig(**config["loss"]), init_weights=init)
    (out / LAST).unlink(missing_ok=True)  # the resume point is no longer needed; model.pt is final
    (out / PLANNER).write_text(json.dumps(config["planner"], indent=2, sort_keys=True))
    (out / HISTORY).write_text(json.dumps({"history": result.history, "steps": result.steps,
                                           "samples_per_s": result.samples_per_s}, indent=2))
