"""The training loop: a small loop with hooks (after detectron2's train_loop), Adam, exact resume.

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
from tqdm import tqdm

from selfd.errors import SelfdError
from selfd.train.augment import AugmentConfig, photometric
from selfd.train.checkpoint import (final_state, load_model_weights, restore_training_state, save_checkpoint,
                                    training_state)
from selfd.train.ddp import (DistContext, ShardedBatchSampler, all_reduce_sum, setup_distributed,
                             steps_per_epoch)

LAST, FINAL = "last.pt", "model.pt"


@dataclass
class TrainConfig:
    epochs: int = 10
    batch_size: int = 32  # global: split over torchrun processes
    lr: float = 1e-3
    weight_decay: float = 0.0
    num_workers: int = 0
    seed: int = 0
    device: str = "auto"  # "cpu" | "cuda" | "auto"
    amp: bool = False  # bf16 autocast; CUDA only, ignored on the CPU
    channels_last: bool = False
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    checkpoint_every_steps: int | None = None  # last.pt is also written after every epoch
    max_steps: int | None = None
    grad_clip: float | None = None  # max global grad norm
    deterministic: bool = False  # torch.use_deterministic_algorithms (warn only) + no cudnn autotune
    ddp_find_unused: bool = False  # DDP: set for models with parameters some steps leave unused
    fused_adam: bool = True  # one Adam kernel over all parameters: the same update up to rounding
    log_every: int = 16  # steps between host syncs: metrics reach the host, the loss is checked finite
    lr_schedule: str = "constant"  # or "cosine": decay to 0 over the run's steps (not in the paper)


@dataclass
class TrainResult:
    checkpoint: Path  # the final model.pt
    history: list[dict[str, float]]  # per epoch: mean of each loss_fn metric over its steps
    samples_per_s: float  # this call's global samples over its wall time
    steps: int  # global steps done in total (also those before a resume)


@dataclass
class LoopState:
    """What hooks see. `model` is the bare module (not the DDP wrapper)."""

    model: torch.nn.Module
    optimizer: torch.optim.Optimizer
    cfg: TrainConfig
    out_dir: Path
    rank: int = 0
    epoch: int = 0  # epochs finished
    epoch_step: int = 0  # steps done in the current epoch
    step: int = 0  # steps done overall
    metrics: dict[str, float] = field(default_factory=dict)  # the last synced step's (every log_every)
    sums: dict[str, float] = field(default_factory=dict)  # of the current epoch's step metrics
    history: list[dict[str, float]] = field(default_factory=list)


class Hook:
    """Override any of these; they run on every rank, after the loop's own work."""

    def before_train(self, state: LoopState) -> None: ...
    def after_step(self, state: LoopState) -> None: ...
    def after_epoch(self, state: LoopState) -> None: ...
    def after_train(self, state: LoopState) -> None: ...


def dataset_label(dataset, fallback) -> str:
    """What an error message calls `dataset`: its store's path (SampleDataset), else `fallback`."""
    return str(getattr(getattr(dataset, "store", None), "path", None) or fallback)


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


def _epoch_means(sums: dict, steps: int, ctx: DistContext) -> dict[str, float]:
    """Mean of each step metric over the epoch's steps and over ranks."""
    keys = sorted(sums)
    total = all_reduce_sum(torch.tensor([sums[k] for k in keys], dtype=torch.float64), ctx)
    return {k: float(v) / (steps * ctx.world_size) for k, v in zip(keys, total.tolist())}


@dataclass
class _Run:
    """The fixed parts of one train() call, shared by the epoch and step helpers."""

    ctx: DistContext
    net: torch.nn.Module  # the model, or its DDP wrapper
    loader: DataLoader
    loss_fn: Callable
    loss_cfg: object
    n: int
    per_epoch: int
    total: int
    autocast_on: bool
    hooks: Sequence[Hook]
    memory_format: torch.memory_format = torch.contiguous_format
    t0: float = 0.0  # set when the first step starts
    done: int = 0  # samples this rank trained on in this call
    pending: list = field(default_factory=list)  # (step, loss, metrics) not yet synced to the host

    def rate(self) -> float:
        return self.done * self.ctx.world_size / max(time.perf_counter() - self.t0, 1e-9)


def _sync(state: LoopState, run: _Run) -> None:
    """Bring the pending steps' metrics to the host: stop at the first non-finite loss, add to the sums."""
    for step, value, metrics in _host_rows(run.pending):
        if not math.isfinite(value):
            raise SelfdError(f"{state.out_dir}: loss is {value} at step {step}")
        for k, v in metrics.items():
            state.sums[k] = state.sums.get(k, 0.0) + v
        state.metrics = metrics
    run.pending.clear()


def _train_step(state: LoopState, run: _Run, batch: dict) -> None:
    cfg, ctx = state.cfg, run.ctx
    seed = _step_seed(cfg.seed, state.step, ctx.rank)
    _seed_global_rng(seed, ctx.device)
    batch = _to_device(batch, ctx.device)
    # after the jitter, whose output is contiguous whatever its input
    batch["image"] = photometric(batch["image"], cfg.augment, seed).contiguous(memory_format=run.memory_format)
    with torch.autocast(ctx.device.type, dtype=torch.bfloat16, enabled=run.autocast_on):
        out = run.net(batch["image"], batch["speed"], batch["command"])
        loss, metrics = run.loss_fn(state.model, out, batch, run.loss_cfg)
    run.pending.append((state.step + 1, loss.detach(), metrics))
    state.optimizer.zero_grad(set_to_none=True)
    for group in state.optimizer.param_groups:
        group["lr"] = lr_at(cfg, state.step, run.total)
    loss.backward()
    if cfg.grad_clip:
        torch.nn.utils.clip_grad_norm_(state.model.parameters(), cfg.grad_clip)
    state.optimizer.step()


def _default_loss(loss_fn, loss_cfg):
    if loss_fn is None:
        from selfd.train.losses import LossConfig, planner_loss
        return planner_loss, LossConfig() if loss_cfg is None else loss_cfg
    return loss_fn, loss_cfg


def _setup(model, cfg, out_dir, n, ctx, init_weights) -> LoopState:
    model.to(ctx.device, memory_format=_memory_format(cfg, ctx.device))
    if init_weights is not None:
        load_model_weights(model, init_weights)
    opt = _adam(model, cfg)
    state = LoopState(model, opt, cfg, out_dir, rank=ctx.rank)
    if (out_dir / LAST).is_file():
        restore_training_state(state, out_dir / LAST, n)
    return state


def train(model: torch.nn.Module, dataset, cfg: TrainConfig, out_dir: str | Path,
          loss_fn: Callable | None = None, loss_cfg=None, hooks: Sequence[Hook] = (),
          init_weights: str | Path | None = None) -> TrainResult:
    """Train `model` on `dataset` (protocol batches); resumes from out_dir/last.pt when present.

    loss_fn(model, out, batch, loss_cfg) -> (loss, {name: float or 0-d tensor}); default planner_loss.
    init_weights: a checkpoint whose model weights start the run (fine-tuning), not its optimiser.
    """
    out_dir = Path(out_dir)
    n = len(dataset)
    if n == 0:
        raise SelfdError(f"{dataset_label(dataset, out_dir)}: cannot train on an empty dataset")
    if cfg.lr_schedule not in LR_SCHEDULES:
        raise SelfdError(f"train.lr_schedule: unknown {cfg.lr_schedule!r}; known: {', '.join(LR_SCHEDULES)}")
    loss_fn, loss_cfg = _default_loss(loss_fn, loss_cfg)
    ctx = setup_distributed(cfg.device)
    flags = (torch.are_deterministic_algorithms_enabled(),
             torch.is_deterministic_algorithms_warn_only_enabled(), torch.backends.cudnn.benchmark)
    if cfg.deterministic:
        torch.use_deterministic_algorithms(True, warn_only=True)
    torch.backends.cudnn.benchmark = not cfg.deterministic
    try:
        return _run(model, dataset, cfg, out_dir, loss_fn, loss_cfg, hooks, init_weights, ctx, n)
    finally:  # leave the process as it was: determinism flags, process group
        if cfg.deterministic:
            torch.use_deterministic_algorithms(flags[0], warn_only=flags[1])
        torch.backends.cudnn.benchmark = flags[2]
        if ctx.owns_group:
            dist.destroy_process_group()


def _save_last(state: LoopState, run: _Run) -> None:
    _sync(state, run)  # a checkpoint holds every step's sums, and never a non-finite step
    if run.ctx.is_main:
        save_checkpoint(training_state(state, run.n, run.loss_cfg), state.out_dir / LAST)


def _run_epoch(state: LoopState, run: _Run) -> None:
    """Steps of the current epoch from state.epoch_step on, until it ends or `total` is reached."""
    cfg = state.cfg
    run.loader.batch_sampler.set_epoch(state.epoch, state.epoch_step)
    bar = tqdm(total=run.per_epoch, initial=state.epoch_step, desc=f"epoch {state.epoch + 1}/{cfg.epochs}",
               disable=None if run.ctx.is_main else True, leave=False, dynamic_ncols=True)
    for batch in run.loader:
        _train_step(state, run, batch)
        state.step, state.epoch_step = state.step + 1, state.epoch_step + 1
        run.done += len(batch["image"])
        if state.step % max(cfg.log_every, 1) == 0:  # no per-step host sync
            _sync(state, run)
            bar.set_postfix(loss=f"{state.sums.get('loss', 0.0) / state.epoch_step:.4f}",
                            samples_s=f"{run.rate():.0f}", refresh=False)
        bar.update()
        if cfg.checkpoint_every_steps and state.step % cfg.checkpoint_every_steps == 0:
            _save_last(state, run)
        for h in run.hooks:
            h.after_step(state)
        if state.step >= run.total:
            break
    _sync(state, run)  # the epoch's sums are complete
    bar.close()


def _run(model, dataset, cfg, out_dir, loss_fn, loss_cfg, hooks, init_weights, ctx, n) -> TrainResult:
    sampler = ShardedBatchSampler(n, cfg.batch_size, cfg.seed, ctx.rank, ctx.world_size)
    state = _setup(model, cfg, out_dir, n, ctx, init_weights)
    net = model
    if ctx.world_size > 1:
        ids = [ctx.device.index] if ctx.device.type == "cuda" else None
        net = DistributedDataParallel(model, device_ids=ids, find_unused_parameters=cfg.ddp_find_unused)
    loader = DataLoader(dataset, batch_sampler=sampler, num_workers=cfg.num_workers,
                        pin_memory=ctx.device.type == "cuda", persistent_workers=cfg.num_workers > 0)
    per_epoch = steps_per_epoch(n, cfg.batch_size)
    total = cfg.epochs * per_epoch if cfg.max_steps is None else min(cfg.max_steps, cfg.epochs * per_epoch)
    run = _Run(ctx, net, loader, loss_fn, loss_cfg, n, per_epoch, total,
               cfg.amp and ctx.device.type == "cuda", hooks, _memory_format(cfg, ctx.device))
    model.train()
    for h in hooks:
        h.before_train(state)
    run.t0 = time.perf_counter()
    while state.step < total:
        _run_epoch(state, run)
        if state.epoch_step < per_epoch:
            break  # max_steps reached mid-epoch
        state.history.append(_epoch_means(state.sums, per_epoch, ctx))
        state.epoch, state.epoch_step, state.sums = state.epoch + 1, 0, {}
        _save_last(state, run)
        for h in hooks:
            h.after_epoch(state)
    samples_per_s = run.rate()
    history = list(state.history)
    if state.epoch_step:  # a partial last epoch still reports its mean
        history.append(_epoch_means(state.sums, state.epoch_step, ctx))
        _save_last(state, run)  # where max_steps stopped it (an epoch's end is saved already)
    if ctx.is_main:
        save_checkpoint(final_state(state, history, loss_cfg), out_dir / FINAL)
    if ctx.world_size > 1:
        dist.barrier()  # model.pt exists before any rank returns
    for h in hooks:
        h.after_train(state)
    return TrainResult(out_dir / FINAL, history, samples_per_s, state.step)
