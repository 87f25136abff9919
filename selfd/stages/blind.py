"""blind: the control that sees no image - the strongest predictor of the plan from speed and
command that cross-validation on the source's train split finds (selfd/evaluate/blind.py).

If a trained planner scores no better than this, it does not use the image (the image gate).
Config: {"candidates" (e.g. poly1 .. poly3, knn5 .. knn80, mlp64), "folds", "samples_per_term",
"seed"}. Inputs: "data" (a prepare entry, the source's train split). Output: blind.json (the
chosen member, every candidate's cross-validated ADE, the member's state, the frame size) and
metrics.json (those ADEs). The evaluate stage takes this entry as its "checkpoint": BlindPlanner
follows the planner protocol and ignores the image.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from selfd.core.io import atomic_write, write_json
from selfd.errors import SelfdError
from selfd.evaluate.blind import predict, select
from selfd.stages.prepare import open_store
from selfd.stages.registry import StageContext, stage
from selfd.stages.train import load_planner

BLIND, METRICS = "blind.json", "metrics.json"  # METRICS: the evaluate stage's name, which imports this module


@dataclass(frozen=True)
class BlindConfig:
    image_size: tuple[int, int]  # W x H of the frames it is evaluated on (those it was fit beside)


class BlindPlanner(torch.nn.Module):
    """The planner protocol over a blind member: (image, speed, command) -> plans; the image
    is never read."""

    def __init__(self, fit: dict, image_size: tuple[int, int]):
        super().__init__()
        self.cfg = BlindConfig(tuple(image_size))
        self.horizon, self.state = int(fit["horizon"]), fit["state"]

    def forward(self, image, speed, command) -> dict[str, torch.Tensor]:
        plan = predict(self.state, speed.double().cpu().numpy(), command.long().cpu().numpy())
        return {"waypoints": torch.as_tensor(plan, dtype=torch.float32, device=speed.device).reshape(
                    len(speed), self.horizon, 2),
                "quality_logit": torch.zeros(len(speed), device=speed.device)}


def load_blind(folder: str | Path) -> BlindPlanner:
    data = json.loads((Path(folder) / BLIND).read_text())
    return BlindPlanner(data["fit"], data["image_size"])


def load_model(folder: str | Path) -> torch.nn.Module:
    """What an evaluate stage's "checkpoint" holds: a blind entry or a trained planner."""
    return load_blind(folder) if (Path(folder) / BLIND).is_file() else load_planner(folder)


@stage("blind", version="2")
def blind_stage(config: dict, inputs: dict[str, Path], out: Path, ctx: StageContext) -> None:
    store = open_store(inputs["data"])
    rows = np.flatnonzero(store.labelled)
    if not len(rows):
        raise SelfdError(f"{store.path}: no labelled samples to fit the blind control on")
    fit = select(list(config["candidates"]), store.speeds[rows], store.commands[rows], store.waypoints[rows],
                 store.index["scene"].to_numpy()[rows], int(config["folds"]), int(config["samples_per_term"]),
                 int(config["seed"]))
    with atomic_write(out / BLIND) as f:
        json.dump({"fit": fit, "image_size": [store.width, store.height]}, f, indent=2)
    # the cell logs these as blind/cv/<candidate> and blind/chosen/<member>: the report names the winner
    write_json({"cv": fit["cv"], "chosen": {fit["chosen"]: fit["cv"][fit["chosen"]]}}, out / METRICS)
