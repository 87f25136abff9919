"""The training loop: a small core with hooks (after detectron2's engine/train_loop.py), Adam, exact resume.

The core (`Trainer`) runs epochs of steps, each a forward, a backward and an Adam step; every
`log_every` steps the metrics reach the host, where a non-finite loss stops the run, and add to
the epoch's sums. Its extras are hooks (selfd/train/hooks.py), called in list order at
before_train, before_epoch, after_step, after_epoch and after_train: train() runs
`default_hooks()` (per-epoch history, last.pt, progress bar), then the caller's, and writes
model.pt at the end.

Each step's randomness (augmentation, dropout) is reseeded from (seed, step, rank) and each
epoch's batch order from (seed, epoch), so a run resumed from `last.pt` continues exactly as
if it had never stopped. Under `torchrun` the model is wrapped in DistributedDataParallel and
only rank 0 writes checkpoints and progress bars.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader

from selfd.data.dataset import dataset_label
from selfd.errors import SelfdError
from selfd.train.augment import photometric
from selfd.train.config import LossConfig, TrainConfig
from selfd.train.checkpoint import FINAL, final_state, load_model_weights, save_checkpoint
from selfd.train.ddp import DistContext, ShardedBatchSampler, setup_distributed, steps_per_epoch
from selfd.train.hooks import Hook, default_hooks


@dataclass
class TrainResult:
    checkpoint: Path  # the final model.pt
    history: list[dict[str, float]]  # per epoch: mean of each loss_fn metric over its steps (HistoryHook)
    samples_per_s: float  # this call's global samples over its wall time
    steps: int  # global steps done in total (also those before a resume)


LR_SCHEDULES = ("constant", "cosine")


def lr_at(cfg: TrainConfig, step: int, total: int) -> float:
    """The lr of 0-based step `step` of `total`: a function of the step alone, so a resumed run
    continues the schedule (torch's CosineAnnealingLR with T_max = total, stepped per step)."""
    if cfg.lr_schedule == "cosine":
        return cfg.lr * 0.5 * (1.0 + math.cos(math.pi * step / total))
    return cfg.lr


def _step_seed(seed: int, step: int, rank: int) -> int:
    return ((seed * 1_000_003 + step) * 1024 + rank) % 2**63


def _seed_global_rng(seed: int, device: torch.device) -> None:
    """Seed the generators dropout draws from (torch.manual_seed does every device and is slower)."""
    torch.default_generator.manual_seed(seed)
    if device.type == "cuda":
        torch.cuda.default_generators[device.index].manual_seed(seed)


def _to_device(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


def _memory_format(cfg: TrainConfig, device: torch.device) -> torch.memory_format:
    """channels_last when asked, and always for bf16 on CUDA (tensor cores want NHWC)."""
    fast = cfg.channels_last or (cfg.amp and device.type == "cuda")
    return torch.channels_last if fast else torch.contiguous_format


def _adam(model: torch.nn.Module, cfg: TrainConfig) -> torch.optim.Optimizer:
    """Adam, fused where asked and torch has a fused kernel for every parameter."""
    params = list(model.parameters())
    fused = cfg.fused_adam and all(p.device.type in ("cpu", "cuda") and p.dtype.is_floating_point for p in params)
    return torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay, fused=fused or None)


def _host_rows(pending: list[tuple[int, torch.Tensor, dict]]) -> list[tuple[int, float, dict]]:
    """Pending (step, loss, metrics) with their tensors copied to the host in one transfer."""
    tensors = [v.detach().float().reshape(()) for _, loss, m in pending for v in (loss, *m.values())
               if isinstance(v, torch.Tensor)]
    host = iter(torch.stack(tensors).tolist() if tensors else ())
    rows = []
    for step, loss, m in pending:
        values = [next(host) if isinstance(v, torch.Tensor) else float(v) for v in (loss, *m.values())]
        rows.append((step, values[0], dict(zip(m, values[1:]))))
    return rows


@dataclass
class LoopState:
    """What hooks see: the run's fixed facts, its position and its metrics. `model` is the bare
    module (not the DDP wrapper)."""

    model: torch.nn.Module
    optimizer: torch.optim.Optimizer
    cfg: TrainConfig
    out_dir: Path
    ctx: DistContext
    n_samples: int
    loss_cfg: object
    per_epoch: int  # steps per epoch
    total: int  # steps of the whole run (epochs x per_epoch, or max_steps)
    epoch: int = 0  # epochs finished
    epoch_step: int = 0  # steps done in the current epoch
    step: int = 0  # steps done overall
    metrics: dict[str, float] = field(default_factory=dict)  # the last synced step's (every log_every)
    sums: dict[str, float] = field(default_factory=dict)  # of the current epoch's synced step metrics
    epoch_sums: dict[str, float] = field(default_factory=dict)  # the last finished epoch's sums
    history: list[dict[str, float]] = field(default_factory=list)  # per epoch (HistoryHook)
    samples: int = 0  # samples this rank trained on in this call
    t0: float = 0.0  # when this call's first step started
    pending: list = field(default_factory=list)  # (step, loss, metrics) not yet synced to the host

    @property
    def is_main(self) -> bool:
        return self.ctx.is_main

    def log_step(self) -> bool:
        """Whether the core brought the metrics to the host after this step (every log_every)."""
        return self.step % max(self.cfg.log_every, 1) == 0

    def sync(self) -> None:
        """Bring the pending steps' metrics to the host: stop at the first non-finite loss, add to the sums."""
        for step, value, metrics in _host_rows(self.pending):
            if not math.isfinite(value):
                raise SelfdError(f"{self.out_dir}: loss is {value} at step {step}")
            for k, v in metrics.items():
                self.sums[k] = self.sums.get(k, 0.0) + v
            self.metrics = metrics
        self.pending.clear()

    def samples_per_s(self) -> float:
        """This call's global samples over its wall time so far."""
        return self.samples * self.ctx.world_size / max(time.perf_counter() - self.t0, 1e-9)


class Trainer:
    """The core, as detectron2's TrainerBase: train() calls the hooks' before_train, then per epoch
    before_epoch, the steps with after_step after each, after_epoch, and at the end after_train;
    then it writes model.pt. Each hook method runs in list order, on every rank."""

    def __init__(self, state: LoopState, net: torch.nn.Module, loader: DataLoader, loss_fn: Callable,
                 hooks: Sequence[Hook]):
        self.state, self.net, self.loader, self.loss_fn = state, net, loader, loss_fn  # net: model or DDP
        self.hooks = list(hooks)
        self.autocast = state.cfg.amp and state.ctx.device.type == "cuda"
        self.memory_format = _memory_format(state.cfg, state.ctx.device)

    def call(self, event: str) -> None:
        for hook in self.hooks:
            getattr(hook, event)(self.state)

    def train(self) -> TrainResult:
        state = self.state
        state.model.train()
        self.call("before_train")
        state.t0 = time.perf_counter()
        while state.step < state.total:
            self.call("before_epoch")
            self.run_epoch()
            if state.epoch_step < state.per_epoch:
                break  # max_steps reached mid-epoch
            state.epoch, state.epoch_step = state.epoch + 1, 0
            state.epoch_sums, state.sums = state.sums, {}
            self.call("after_epoch")
        samples_per_s = state.samples_per_s()
        self.call("after_train")
        if state.is_main:
            save_checkpoint(final_state(state), state.out_dir / FINAL)
        if state.ctx.world_size > 1:
            dist.barrier()  # model.pt exists before any rank returns
        return TrainResult(state.out_dir / FINAL, list(state.history), samples_per_s, state.step)

    def run_epoch(self) -> None:
        """Steps of the current epoch from state.epoch_step on, until it ends or `total` is reached."""
        state = self.state
        self.loader.batch_sampler.set_epoch(state.epoch, state.epoch_step)
        for batch in self.loader:
            self.run_step(batch)
            state.step, state.epoch_step = state.step + 1, state.epoch_step + 1
            state.samples += len(batch["image"])
            if state.log_step():  # no per-step host sync
                state.sync()
            self.call("after_step")
            if state.step >= state.total:
                break
        state.sync()  # the epoch's sums are complete

    def run_step(self, batch: dict) -> None:
        state, cfg, ctx = self.state, self.state.cfg, self.state.ctx
        seed = _step_seed(cfg.seed, state.step, ctx.rank)
        _seed_global_rng(seed, ctx.device)
        batch = _to_device(batch, ctx.device)
        # after the jitter, whose output is contiguous whatever its input
        batch["image"] = photometric(batch["image"], cfg.augment, seed).contiguous(memory_format=self.memory_format)
        with torch.autocast(ctx.device.type, dtype=torch.bfloat16, enabled=self.autocast):
            out = self.net(batch["image"], batch["speed"], batch["command"])
            loss, metrics = self.loss_fn(state.model, out, batch, state.loss_cfg)
        state.pending.append((state.step + 1, loss.detach(), metrics))
        state.optimizer.zero_grad(set_to_none=True)
        for group in state.optimizer.param_groups:
            group["lr"] = lr_at(cfg, state.step, state.total)
        loss.backward()
        if cfg.grad_clip:
            torch.nn.utils.clip_grad_norm_(state.model.parameters(), cfg.grad_clip)
        state.optimizer.step()


def _default_loss(loss_fn, loss_cfg):
    if loss_fn is None:
        from selfd.train.losses import planner_loss
        return planner_loss, LossConfig() if loss_cfg is None else loss_cfg
    return loss_fn, loss_cfg


def train(model: torch.nn.Module, dataset, cfg: TrainConfig, out_dir: str | Path,
          loss_fn: Callable | None = None, loss_cfg=None, hooks: Sequence[Hook] = (),
          init_weights: str | Path | None = None, base_hooks: Sequence[Hook] | None = None) -> TrainResult:
    """Train `model` on `dataset` (protocol batches); resumes from out_dir/last.pt when present.

    loss_fn(model, out, batch, loss_cfg) -> (loss, {name: float or 0-d tensor}); default planner_loss.
    hooks: run after `base_hooks`, the loop's own (None: default_hooks(cfg)).
    init_weights: a checkpoint whose model weights start the run (fine-tuning), not its optimiser.
    """
    out_dir = Path(out_dir)
    n = len(dataset)
    if n == 0:
        raise SelfdError(f"{dataset_label(dataset, out_dir)}: cannot train on an empty dataset")
    if cfg.lr_schedule not in LR_SCHEDULES:
        raise SelfdError(f"train.lr_schedule: unknown {cfg.lr_schedule!r}; known: {', '.join(LR_SCHEDULES)}")
    loss_fn, loss_cfg = _default_loss(loss_fn, loss_cfg)
    hooks = [*(default_hooks(cfg) if base_hooks is None else base_hooks), *hooks]
    ctx = setup_distributed(cfg.device)
    flags = (torch.are_deterministic_algorithms_enabled(),
             torch.is_deterministic_algorithms_warn_only_enabled(), torch.backends.cudnn.benchmark)
    if cfg.deterministic:
        torch.use_deterministic_algorithms(True, warn_only=True)
    torch.backends.cudnn.benchmark = not cfg.deterministic
    try:
        return _trainer(model, dataset, cfg, out_dir, loss_fn, loss_cfg, hooks, init_weights, ctx).train()
    finally:  # leave the process as it was: determinism flags, process group
        if cfg.deterministic:
            torch.use_deterministic_algorithms(flags[0], warn_only=flags[1])
        torch.backends.cudnn.benchmark = flags[2]
        if ctx.owns_group:
            dist.destroy_process_group()


def _trainer(model, dataset, cfg, out_dir, loss_fn, loss_cfg, hooks, init_weights, ctx) -> Trainer:
    """The model on its device (with init_weights), its Adam, the DDP wrapper and the loader."""
    n = len(dataset)
    sampler = ShardedBatchSampler(n, cfg.batch_size, cfg.seed, ctx.rank, ctx.world_size)
    model.to(ctx.device, memory_format=_memory_format(cfg, ctx.device))
    if init_weights is not None:
        load_model_weights(model, init_weights)
    per_epoch = steps_per_epoch(n, cfg.batch_size)
    total = cfg.epochs * per_epoch if cfg.max_steps is None else min(cfg.max_steps, cfg.epochs * per_epoch)
    state = LoopState(model, _adam(model, cfg), cfg, out_dir, ctx, n, loss_cfg, per_epoch, total)
    net = model
    if ctx.world_size > 1:
        ids = [ctx.device.index] if ctx.device.type == "cuda" else None
        net = DistributedDataParallel(model, device_ids=ids, find_unused_parameters=cfg.ddp_find_unused)
    loader = DataLoader(dataset, batch_sampler=sampler, num_workers=cfg.num_workers,
                        pin_memory=ctx.device.type == "cuda", persistent_workers=cfg.num_workers > 0)
    return Trainer(state, net, loader, loss_fn, hooks)
