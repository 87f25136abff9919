"""blind: the control that sees no image - per-command least squares of the plan on speed.

For each command, every waypoint coordinate is a polynomial in speed of degree `degree`, fit
on the labelled rows of the input store. A command with fewer than `samples_per_term`
samples per coefficient gets fewer terms (down to a constant); a command with no sample
gets the fit over every command. If a trained planner scores no better than this, it does
not use the image (issue 11's image gate).

Config: {"degree", "samples_per_term"}. Inputs: "data" (a prepare entry, the source's train
split). Output: blind.json (the coefficients and the frame size). The evaluate stage takes
this entry as its "checkpoint": BlindPlanner follows the planner protocol and ignores the image.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from selfd.core.io import atomic_write
from selfd.data.schema import COMMANDS
from selfd.errors import SelfdError
from selfd.stages.prepare import open_store
from selfd.stages.registry import StageContext, stage
from selfd.stages.train import load_planner

BLIND = "blind.json"


def _powers(speed: np.ndarray, terms: int) -> np.ndarray:
    return np.asarray(speed, np.float64)[:, None] ** np.arange(terms)


def fit_poly(speed: np.ndarray, targets: np.ndarray, degree: int, samples_per_term: int) -> np.ndarray:
    """Least-squares coefficients (degree + 1, D) of targets (n, D) on 1, s, .., s^degree; the
    terms beyond n // samples_per_term (at least 1) are left at 0."""
    terms = int(np.clip(len(speed) // max(samples_per_term, 1), 1, degree + 1))
    coef = np.zeros((degree + 1, targets.shape[1]))
    coef[:terms] = np.linalg.lstsq(_powers(speed, terms), targets, rcond=None)[0]
    return coef


def fit_blind(speeds, commands, waypoints, degree: int = 1, samples_per_term: int = 10) -> dict:
    """{"degree", "horizon", "commands": {name: {"n", "coef" (degree + 1) x (K * 2)}}}."""
    speeds, commands = np.asarray(speeds, np.float64), np.asarray(commands)
    waypoints = np.asarray(waypoints, np.float64)
    if not len(speeds):
        raise SelfdError("blind: no labelled samples to fit on")
    flat = waypoints.reshape(len(waypoints), -1)
    pooled = fit_poly(speeds, flat, degree, samples_per_term)
    fits = {}
    for c, name in enumerate(COMMANDS):
        rows = commands == c
        coef = fit_poly(speeds[rows], flat[rows], degree, samples_per_term) if rows.any() else pooled
        fits[name] = {"n": int(rows.sum()), "coef": coef.tolist()}
    return {"degree": degree, "horizon": waypoints.shape[1], "commands": fits}


@dataclass(frozen=True)
class BlindConfig:
    image_size: tuple[int, int]  # W x H of the frames it is evaluated on (those it was fit beside)


class BlindPlanner(torch.nn.Module):
    """The planner protocol over a fit_blind model: (image, speed, command) -> plans; the image
    is never read."""

    def __init__(self, fit: dict, image_size: tuple[int, int]):
        super().__init__()
        self.cfg = BlindConfig(tuple(image_size))
        self.horizon = int(fit["horizon"])
        coef = [fit["commands"][name]["coef"] for name in COMMANDS]
        self.register_buffer("coef", torch.tensor(coef, dtype=torch.float64))  # (commands, terms, K * 2)

    def forward(self, image, speed, command) -> dict[str, torch.Tensor]:
        powers = speed.double()[:, None] ** torch.arange(self.coef.shape[1], device=speed.device)
        plan = torch.einsum("nt,ntd->nd", powers, self.coef[command.long()])
        return {"waypoints": plan.float().reshape(len(speed), self.horizon, 2),
                "quality_logit": torch.zeros(len(speed), device=speed.device)}


def load_blind(folder: str | Path) -> BlindPlanner:
    data = json.loads((Path(folder) / BLIND).read_text())
    return BlindPlanner(data["fit"], data["image_size"])


def load_model(folder: str | Path) -> torch.nn.Module:
    """What an evaluate stage's "checkpoint" holds: a blind entry or a trained planner."""
    return load_blind(folder) if (Path(folder) / BLIND).is_file() else load_planner(folder)


@stage("blind", version="1")
def blind_stage(config: dict, inputs: dict[str, Path], out: Path, ctx: StageContext) -> None:
    store = open_store(inputs["data"])
    rows = np.flatnonzero(store.labelled)
    if not len(rows):
        raise SelfdError(f"{store.path}: no labelled samples to fit the blind control on")
    fit = fit_blind(store.speeds[rows], store.commands[rows], store.waypoints[rows],
                    int(config["degree"]), int(config["samples_per_term"]))
    with atomic_write(out / BLIND) as f:
        json.dump({"fit": fit, "image_size": [store.width, store.height]}, f, indent=2)
