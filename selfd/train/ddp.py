"""Torchrun process groups, and the seeded batch order shared by 1 and N processes.

When launched by `torchrun` (WORLD_SIZE > 1) the loop joins a process group: gloo on the
CPU, NCCL on CUDA. Every rank draws the same permutation of the dataset per epoch (seeded
by (seed, epoch)) and takes its slice of each global batch, so N processes see exactly the
global batches one process would (what torch's DistributedSampler does, plus starting
mid-epoch without loading the skipped samples, which exact resume needs).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist

from selfd.core.device import resolve_device
from selfd.errors import SelfdError


@dataclass
class DistContext:
    rank: int
    world_size: int
    device: torch.device
    owns_group: bool  # this call created the process group, so it tears it down

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def setup_distributed(device_name: str) -> DistContext:
    """Join the torchrun process group when WORLD_SIZE > 1, else a one-process context."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    device = resolve_device(device_name, local_rank if world > 1 else 0)
    if world <= 1:
        return DistContext(0, 1, device, owns_group=False)
    owns = not dist.is_initialized()
    if owns:
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return DistContext(dist.get_rank(), dist.get_world_size(), device, owns_group=owns)


def all_reduce_sum(values: torch.Tensor, ctx: DistContext) -> torch.Tensor:
    """Sum a float tensor over ranks (identity for one process)."""
    if ctx.world_size > 1:
        values = values.to(ctx.device)
        dist.all_reduce(values)
    return values.cpu()


def steps_per_epoch(n: int, batch_size: int) -> int:
    """Full global batches only (a short last batch would weight its samples more); one if n < batch."""
    return max(1, n // batch_size)


class ShardedBatchSampler:
    """Batches of indices for one rank: slice `rank` of each global batch of a seeded permutation.

    Call set_epoch(epoch, start) before each pass; `start` skips global batches already done.
    """

    def __init__(self, n: int, batch_size: int, seed: int, rank: int = 0, world_size: int = 1):
        if batch_size % world_size:
            raise SelfdError(f"batch_size {batch_size} does not split over {world_size} processes")
        if n < world_size:
            raise SelfdError(f"{n} samples cannot be shared by {world_size} processes")
        self.n, self.batch_size, self.seed = n, batch_size, seed
        self.rank, self.world_size = rank, world_size
        self.epoch, self.start = 0, 0

    def set_epoch(self, epoch: int, start: int = 0) -> None:
        self.epoch, self.start = epoch, start

    def __len__(self) -> int:
        return steps_per_epoch(self.n, self.batch_size) - self.start

    def __iter__(self):
        g = torch.Generator().manual_seed(self.seed * 1_000_003 + self.epoch)
        perm = torch.randperm(self.n, generator=g)
        size = min(self.batch_size, self.n)
        for step in range(self.start, steps_per_epoch(self.n, self.batch_size)):
            batch = perm[step * size:(step + 1) * size]
            yield batch.tensor_split(self.world_size)[self.rank].tolist()
