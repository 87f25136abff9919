"""The training loop's hooks (selfd/train/hooks.py): a caller's hook sees every step and epoch in
order, after the loop's own; the default list; and the extras are extras: without the progress
bar the weights and checkpoints are the same, and the bare core trains the same weights."""
from __future__ import annotations

import random

import numpy as np
import pytest
import torch
from test_train import FailAt, ToyDataset, ToyPlanner, run_toy, same_weights, toy_config, toy_loss

from selfd.train.checkpoint import load_checkpoint
from selfd.train.hooks import CheckpointHook, HistoryHook, Hook, ProgressHook, default_hooks
from selfd.train.loop import train

PER_EPOCH = 5  # the toy set: 40 samples, batches of 8


class Record(Hook):
    """(event, epoch, epoch_step, step) of every call, and what the loop's own hooks had done by then."""

    def __init__(self):
        self.events, self.seen = [], []

    def _log(self, event, state):
        self.events.append((event, state.epoch, state.epoch_step, state.step))

    def before_train(self, state):
        self._log("before_train", state)

    def before_epoch(self, state):
        self._log("before_epoch", state)

    def after_step(self, state):
        self._log("after_step", state)

    def after_epoch(self, state):
        self._log("after_epoch", state)
        last = load_checkpoint(state.out_dir / "last.pt")  # written before this hook runs
        self.seen.append((len(state.history), last["step"], len(last["history"])))

    def after_train(self, state):
        self._log("after_train", state)


def expected(start: int, stop: int, partial: bool = False) -> list[tuple]:
    """The calls of a run from step `start` to `stop` (0-based global steps)."""
    events = [("before_train", start // PER_EPOCH, start % PER_EPOCH, start)]
    for step in range(start, stop):
        epoch, at = divmod(step, PER_EPOCH)
        if step == start or at == 0:
            events.append(("before_epoch", epoch, at, step))
        events.append(("after_step", epoch, at + 1, step + 1))
        if at + 1 == PER_EPOCH:
            events.append(("after_epoch", epoch + 1, 0, step + 1))
    end = events[-1][1:]
    return events + [("after_train", *end)]


def test_a_hook_sees_every_step_and_epoch_after_the_loops_own(tmp_path):
    record = Record()
    _, res = run_toy(tmp_path, hooks=[record])
    assert record.events == expected(0, 10)
    assert record.seen == [(1, 5, 1), (2, 10, 2)]  # the epoch's mean, then last.pt, then this hook
    assert res.steps == 10 and len(res.history) == 2


def test_a_resumed_or_cut_run_shows_its_hooks_the_steps_it_does(tmp_path):
    with pytest.raises(RuntimeError, match="step 7"):
        run_toy(tmp_path / "resumed", hooks=[FailAt(7)])  # last.pt at step 6
    record = Record()
    run_toy(tmp_path / "resumed", hooks=[record])
    assert record.events == expected(6, 10)
    record, progress = Record(), ProgressHook()
    res = train(ToyPlanner(), ToyDataset(), toy_config(max_steps=4), tmp_path / "cut", toy_loss,
                hooks=[record], base_hooks=[HistoryHook(), CheckpointHook(3), progress])
    assert record.events == expected(0, 4)  # no after_epoch for the partial one
    assert len(res.history) == 1 and progress.bar is None  # its mean; its bar closed


def test_default_hooks_are_history_checkpoint_progress():
    hooks = default_hooks(toy_config(checkpoint_every_steps=7))
    assert [type(h) for h in hooks] == [HistoryHook, CheckpointHook, ProgressHook]
    assert hooks[1].every == 7


def _same(a, b) -> bool:
    """Checkpoint contents equal: tensors bit for bit, containers element by element."""
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b)
    if isinstance(a, dict):
        return isinstance(b, dict) and list(a) == list(b) and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


class Snapshots(Hook):
    """last.pt's contents after every step and epoch."""

    def __init__(self):
        self.states = []

    def after_step(self, state):
        path = state.out_dir / "last.pt"
        self.states.append(load_checkpoint(path) if path.exists() else None)

    after_epoch = after_step


def _run(out_dir, base_hooks):
    random.seed(0), np.random.seed(0)  # last.pt holds the global generators' states too
    snaps = Snapshots()
    model = ToyPlanner()
    res = train(model, ToyDataset(), toy_config(), out_dir, toy_loss, hooks=[snaps], base_hooks=base_hooks)
    return model, res, snaps.states


def test_without_the_progress_bar_the_same_weights_and_checkpoints(tmp_path):
    model, res, snaps = _run(tmp_path / "default", None)
    bare = [h for h in default_hooks(toy_config()) if not isinstance(h, ProgressHook)]
    model2, res2, snaps2 = _run(tmp_path / "no_bar", bare)
    assert same_weights(model, model2) and res.history == res2.history
    assert len(snaps) == 12 and snaps[2] is not None and _same(snaps, snaps2)
    assert _same(load_checkpoint(res.checkpoint), load_checkpoint(res2.checkpoint))


def test_the_core_alone_trains_the_same_weights_and_writes_only_model_pt(tmp_path):
    model, res, _ = _run(tmp_path / "default", None)
    core, res2, snaps = _run(tmp_path / "core", [])
    assert same_weights(model, core) and res2.steps == res.steps == 10
    assert res2.history == [] and snaps == [None] * 12  # no HistoryHook, no CheckpointHook
    assert [p.name for p in (tmp_path / "core").iterdir()] == ["model.pt"]
