"""The training loop's extras as hooks (after detectron2's engine/hooks.py): the per-epoch history,
the resume point last.pt, the progress bar.

`default_hooks()` is the one place their list is built; train() (selfd/train/loop.py) runs it,
then the caller's hooks. Order matters at an epoch's end: the history first, since last.pt holds
the epoch's mean. Removing a hook removes only its extra: the weights come out the same.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from tqdm import tqdm

from selfd.train.checkpoint import LAST, restore_training_state, save_checkpoint, training_state
from selfd.train.ddp import DistContext, all_reduce_sum

if TYPE_CHECKING:
    from selfd.train.config import TrainConfig
    from selfd.train.loop import LoopState


class Hook:
    """Override any of these. Each runs on every rank, in list order, after the loop core's work:

    before_train  the run is set up (model on its device, optimiser, loader), no step done yet;
    before_epoch  an epoch (or the rest of one, on resume) is about to start;
    after_step    state.step and state.epoch_step count the step;
    after_epoch   an epoch finished: state.epoch counts it, state.epoch_step is 0 and state.sums
                  are empty, state.epoch_sums hold its sums (not after a partial last epoch);
    after_train   the steps are done (model.pt is written after these).
    """

    def before_train(self, state: LoopState) -> None: ...
    def before_epoch(self, state: LoopState) -> None: ...
    def after_step(self, state: LoopState) -> None: ...
    def after_epoch(self, state: LoopState) -> None: ...
    def after_train(self, state: LoopState) -> None: ...


def rank_sums(sums: dict, ctx: DistContext) -> dict[str, float]:
    """Each step metric's sum over ranks (a collective: every rank calls it)."""
    keys = sorted(sums)
    total = all_reduce_sum(torch.tensor([sums[k] for k in keys], dtype=torch.float64), ctx)
    return dict(zip(keys, total.tolist()))


def epoch_means(sums: dict, steps: int, ctx: DistContext) -> dict[str, float]:
    """Mean of each step metric over `steps` steps and over ranks (a collective: every rank calls it)."""
    return {k: float(v) / (steps * ctx.world_size) for k, v in rank_sums(sums, ctx).items()}


class HistoryHook(Hook):
    """state.history: per epoch, the mean of each loss_fn metric over its steps and ranks, and at
    the end a partial last epoch's (max_steps). last.pt holds the finished epochs', model.pt and
    TrainResult all; the train stage writes it to history.json, whose curves selfd/tracking logs."""

    def after_epoch(self, state: LoopState) -> None:
        state.history.append(epoch_means(state.epoch_sums, state.per_epoch, state.ctx))

    def after_train(self, state: LoopState) -> None:
        if state.epoch_step:
            state.history.append(epoch_means(state.sums, state.epoch_step, state.ctx))


class CheckpointHook(Hook):
    """last.pt, the resume point: train() continues from out_dir/last.pt when there is one; it is
    written every `every` steps (None: only at epoch ends), at each epoch's end and where max_steps
    stops the run. Rank 0 writes it atomically (selfd/train/checkpoint.py); it holds every step's
    sums and never a step with a non-finite loss."""

    def __init__(self, every: int | None = None):
        self.every = every

    def before_train(self, state: LoopState) -> None:
        if (state.out_dir / LAST).is_file():
            restore_training_state(state, state.out_dir / LAST)

    def after_step(self, state: LoopState) -> None:
        if self.every and state.step % self.every == 0:
            self.save(state)

    def after_epoch(self, state: LoopState) -> None:
        self.save(state)

    def after_train(self, state: LoopState) -> None:
        if state.epoch_step:  # stopped mid-epoch by max_steps (an epoch's end is saved already)
            self.save(state)

    @staticmethod
    def save(state: LoopState) -> None:
        """A collective (every rank saves at the same steps): rank 0 writes the epoch's sums over
        all ranks, since its own are only its share of them."""
        state.sync()  # every step's metrics checked and summed
        sums = rank_sums(state.sums, state.ctx)
        if state.is_main:
            save_checkpoint(training_state(state, sums), state.out_dir / LAST)


class ProgressHook(Hook):
    """A tqdm bar per epoch on rank 0 (tqdm leaves it out where stderr is not a terminal): its
    steps and, every log_every steps, the epoch's mean loss so far and the samples/s."""

    def __init__(self):
        self.bar: tqdm | None = None

    def before_epoch(self, state: LoopState) -> None:
        self.bar = tqdm(total=state.per_epoch, initial=state.epoch_step,
                        desc=f"epoch {state.epoch + 1}/{state.cfg.epochs}",
                        disable=None if state.is_main else True, leave=False, dynamic_ncols=True)

    def after_step(self, state: LoopState) -> None:
        if state.log_step():  # the metrics are on the host: no sync of our own
            self.bar.set_postfix(loss=f"{state.sums.get('loss', 0.0) / state.epoch_step:.4f}",
                                 samples_s=f"{state.samples_per_s():.0f}", refresh=False)
        self.bar.update()

    def after_epoch(self, state: LoopState) -> None:
        self.close()

    def after_train(self, state: LoopState) -> None:
        self.close()  # a partial last epoch's bar

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def default_hooks(cfg: TrainConfig) -> list[Hook]:
    """The loop's own hooks, in the order they run: history, last.pt, progress bar."""
    return [HistoryHook(), CheckpointHook(cfg.checkpoint_every_steps), ProgressHook()]
