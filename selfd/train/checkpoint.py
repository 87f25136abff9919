"""Checkpoints: written whole or not at all, read back with one-line errors.

`last.pt` (resumable: model, optimiser, config, position, RNG states; the loop's CheckpointHook,
selfd/train/hooks.py) and `model.pt` (the final weights; the loop's core) are written to a
temporary file in the same directory and renamed with os.replace, so a killed run never leaves a
truncated checkpoint behind.
"""
from __future__ import annotations

import dataclasses
import random
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from selfd.core.io import atomic_write
from selfd.errors import SelfdError

if TYPE_CHECKING:
    from selfd.train.loop import LoopState

LAST, FINAL = "last.pt", "model.pt"
_RESUME_KEYS = ("batch_size", "seed")  # the config fields that fix the sequence of batches
_RESUMABLE = ("optimizer", "config", "n_samples", "epoch", "epoch_step", "step", "sums", "history", "rng")


class CheckpointError(SelfdError):
    """A checkpoint file that cannot be read or does not fit the model."""


def save_checkpoint(state: dict, path: str | Path) -> Path:
    """torch.save `state` to `path` atomically."""
    with atomic_write(path, "wb") as f:
        torch.save(state, f)
    return path


def load_checkpoint(path: str | Path) -> dict:
    """Read a checkpoint onto the CPU; SelfdError naming the file when it is missing or unreadable."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # truncated zip, pickle garbage, foreign format
        first = (str(e).strip().splitlines() or [""])[0][:200]
        raise CheckpointError(f"{path}: unreadable checkpoint ({type(e).__name__}: {first})") from None
    if not isinstance(state, dict):
        raise CheckpointError(f"{path}: not a checkpoint (holds a {type(state).__name__}, not a dict)")
    return state


def _fit_problem(model: torch.nn.Module, weights: dict) -> str | None:
    """Describe the first way `weights` does not fit `model`, or None when it fits."""
    own = model.state_dict()
    missing = [k for k in own if k not in weights]
    extra = [k for k in weights if k not in own]
    wrong = [k for k in own if k in weights and tuple(weights[k].shape) != tuple(own[k].shape)]
    if wrong:
        k = wrong[0]
        return (f"{len(wrong)} tensors of another shape, e.g. {k!r} is "
                f"{tuple(weights[k].shape)} in the file, {tuple(own[k].shape)} in the model")
    if missing:
        return f"{len(missing)} tensors missing, e.g. {missing[0]!r}"
    if extra:
        return f"{len(extra)} unexpected tensors, e.g. {extra[0]!r}"
    return None


def load_model_weights(model: torch.nn.Module, path: str | Path) -> dict:
    """Load the model weights of a checkpoint (ours with a "model" entry, or a bare state_dict).

    Returns the whole checkpoint dict.
    """
    state = load_checkpoint(path)
    weights = state.get("model", state)
    if not isinstance(weights, dict) or not all(isinstance(v, torch.Tensor) for v in weights.values()):
        raise CheckpointError(f"{path}: holds no model weights")
    problem = _fit_problem(model, weights)
    if problem:
        raise CheckpointError(f"{path}: checkpoint does not fit this model: {problem}")
    model.load_state_dict(weights)
    return state


def rng_state() -> dict:
    """The global RNG states (torch CPU and CUDA, numpy, python), as torch-loadable values."""
    np_state = np.random.get_state()
    state = {
        "torch": torch.get_rng_state(),
        "numpy": {"key": torch.from_numpy(np_state[1].astype(np.int64)), "pos": int(np_state[2]),
                  "has_gauss": int(np_state[3]), "gauss": float(np_state[4])},
        "python": random.getstate(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict) -> None:
    """Restore what rng_state() returned."""
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state(("MT19937", n["key"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["gauss"]))
    py = state["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _as_dict(obj) -> dict | None:
    return dataclasses.asdict(obj) if dataclasses.is_dataclass(obj) else None


def training_state(state: LoopState, sums: dict[str, float]) -> dict:
    """What last.pt holds: enough to continue the loop exactly where it stopped. Its history is
    the finished epochs' (a partial epoch's mean is made again from `sums`, the current epoch's
    step metrics summed over ranks)."""
    return {"model": state.model.state_dict(), "optimizer": state.optimizer.state_dict(),
            "config": dataclasses.asdict(state.cfg), "loss_config": _as_dict(state.loss_cfg),
            "n_samples": state.n_samples, "epoch": state.epoch, "epoch_step": state.epoch_step,
            "step": state.step, "sums": dict(sums), "history": list(state.history[:state.epoch]),
            "rng": rng_state()}


def final_state(state: LoopState) -> dict:
    """What model.pt holds: the weights and how they were trained."""
    return {"model": state.model.state_dict(), "config": dataclasses.asdict(state.cfg),
            "loss_config": _as_dict(state.loss_cfg), "step": state.step, "history": list(state.history)}


def restore_training_state(state: LoopState, path: Path) -> None:
    """Load last.pt into `state`; refuse one written by a run with another batch sequence."""
    ckpt = load_model_weights(state.model, path)
    missing = [k for k in _RESUMABLE if k not in ckpt]
    if missing:
        raise CheckpointError(f"{path}: not a resumable checkpoint (no {missing[0]!r}); "
                              "use it as init_weights or remove it")
    saved = {k: ckpt["config"][k] for k in _RESUME_KEYS} | {"n_samples": ckpt["n_samples"]}
    now = {k: getattr(state.cfg, k) for k in _RESUME_KEYS} | {"n_samples": state.n_samples}
    if saved != now:
        raise CheckpointError(f"{path}: written by another run ({saved}, this run has {now}); "
                              "use a new output directory")
    state.optimizer.load_state_dict(ckpt["optimizer"])
    state.epoch, state.epoch_step, state.step = ckpt["epoch"], ckpt["epoch_step"], ckpt["step"]
    # the sums are over ranks: rank 0 carries them on, the others start from zero
    state.sums = {k: v if state.is_main else 0.0 for k, v in ckpt["sums"].items()}
    state.history = list(ckpt["history"])
    set_rng_state(ckpt["rng"])
