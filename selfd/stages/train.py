"""train: a planner trained on a prepared store (optionally starting from another's weights).

Config: {"planner": PlannerConfig fields, with `camera` the world preset (or closed-loop suite,
selfd/evaluate/suites.py) whose camera the cil baseline projects with (None otherwise);
"train": TrainConfig fields that change the result; "loss": LossConfig fields; optional "fixmatch": FixMatchConfig fields}. Inputs, one of:
  "data"                a prepare entry: supervised training on its labelled rows;
  "data", "unlabelled"  with config "fixmatch": FixMatch on the labelled store + web frames;
  "labels", "frames"    a label entry and the prepare entry it labelled: pre-training on the
                        pseudo-labels. An epoch is sized by the frames, not the labels (S
                        queries per frame would make it S times longer): the run stops after
                        epochs x frames / batch steps, each a shuffled draw of labels,
                        with last.pt after each frames / batch of them (so a killed
                        pre-training resumes) unless checkpoint_every_steps says otherwise;
plus optional "init" (a train entry whose weights it starts from).
Output: model.pt, planner.json (what load_planner needs), history.json (with the weights'
digest, which identifies the result: selfd-cache verify). The stage is resumable: a died attempt
left last.pt in the temp dir and train() continues from it.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path

import numpy as np
import torch

from selfd.core.camera import Camera
from selfd.core.input_size import check_input_size
from selfd.data.dataset import SampleDataset
from selfd.data.pseudo import PseudoLabelDataset
from selfd.errors import SelfdError
from selfd.evaluate.suites import SUITES, get_suite
from selfd.models import Planner, PlannerConfig, build_planner
from selfd.stages.prepare import open_store
from selfd.stages.registry import StageContext, stage
from selfd.train.checkpoint import FINAL, LAST, load_checkpoint, load_model_weights
from selfd.train.config import AugmentConfig, FixMatchConfig, LossConfig, TrainConfig
from selfd.train.fixmatch import FixMatchDataset, fixmatch_loss
from selfd.train.loop import train
from selfd.train.losses import planner_loss
from selfd.world.presets import get_preset

LABELS = "labels"  # a label entry's pseudo-labelled set (selfd/stages/label.py)
PLANNER = "planner.json"
HISTORY = "history.json"


def fixed_camera(name: str, size: tuple[int, int]) -> Camera:
    """The cil baseline's projection: a suite's camera, or a world preset rig's first draw."""
    if name in SUITES:
        return get_suite(name).camera(*size)
    return get_preset(name).rig.sample(np.random.default_rng(0), *size)


def planner_config(d: dict) -> PlannerConfig:
    values = dict(d)
    size = tuple(values.pop("image_size"))
    camera = values.pop("camera", None)
    return PlannerConfig(**values, image_size=size, camera=fixed_camera(camera, size) if camera else None)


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


def state_digest(weights: dict[str, torch.Tensor]) -> str:
    """sha256 of a state_dict: each tensor's name, dtype, shape and bytes, in name order
    (model.pt's bytes also hold the runtime config, so they are not the result)."""
    h = hashlib.sha256()
    for name in sorted(weights):
        t = weights[name].detach().cpu()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.contiguous().reshape(-1).view(torch.uint8).numpy().tobytes())  # canonical layout
    return h.hexdigest()


def weights_digest(folder: Path) -> str:
    """The digest of a train entry's result: its model.pt weights."""
    state = load_checkpoint(Path(folder) / FINAL)
    return state_digest(state.get("model", state))


def training_data(config: dict, inputs: dict[str, Path], tcfg: TrainConfig, pcfg: PlannerConfig):
    """(dataset, train config, loss function, loss config) for the inputs' kind of training."""
    loss = LossConfig(**config["loss"])
    if "labels" in inputs:
        frames = open_store(inputs["frames"])
        check_input_size(frames, pcfg)
        data = PseudoLabelDataset(frames, Path(inputs["labels"]) / LABELS)
        n = len(np.unique(data.labels.frames))
        steps = math.ceil(tcfg.epochs * n / tcfg.batch_size)
        steps = steps if tcfg.max_steps is None else min(steps, tcfg.max_steps)
        epoch = math.ceil(n / tcfg.batch_size)
        # the loop sees one long epoch of S x frames labels: last.pt after each frames-sized one instead
        every = tcfg.checkpoint_every_steps or epoch
        return data, dataclasses.replace(tcfg, max_steps=steps, checkpoint_every_steps=every), planner_loss, loss
    store = open_store(inputs["data"])
    check_input_size(store, pcfg)
    if "fixmatch" in config:
        web = open_store(inputs["unlabelled"])
        check_input_size(web, pcfg)
        fm = FixMatchConfig(**config["fixmatch"], supervised=loss)
        return FixMatchDataset(store, web, fm), tcfg, fixmatch_loss, fm
    rows = np.flatnonzero(store.labelled)
    if not len(rows):
        raise SelfdError(f"{store.path}: no labelled samples to train on")
    return SampleDataset(store, rows), tcfg, planner_loss, loss


# 2: seeded from train.seed before the planner is built (1 drew its init from an unseeded generator)
@stage("train", version="2", resumable=True, seed="train.seed", digest=weights_digest)
def train_stage(config: dict, inputs: dict[str, Path], out: Path, ctx: StageContext) -> None:
    pcfg = planner_config(config["planner"])
    data, tcfg, loss_fn, loss_cfg = training_data(config, inputs, train_config(config["train"], ctx), pcfg)
    init = inputs["init"] / FINAL if "init" in inputs else None
    model = build_planner(pcfg)
    result = train(model, data, tcfg, out, loss_fn, loss_cfg, init_weights=init)
    (out / LAST).unlink(missing_ok=True)  # the resume point is no longer needed; model.pt is final
    (out / PLANNER).write_text(json.dumps(config["planner"], indent=2, sort_keys=True))
    (out / HISTORY).write_text(json.dumps({"history": result.history, "steps": result.steps,
                                           "samples_per_s": result.samples_per_s,
                                           "weights_sha256": state_digest(model.state_dict())}, indent=2))
