"""FixMatch for the planner (Table 2's mixing baseline; Sohn et al. 2020), for selfd.train.loop.train:

    data = FixMatchDataset(source_store, web_store, FixMatchConfig(ratio=1.0))
    train(model, data, train_cfg, out, loss_fn=fixmatch_loss, loss_cfg=FixMatchConfig(ratio=1.0))

Batches mix labelled source rows and unlabelled web frames: an epoch holds every source row
and every web frame at least once, with `ratio` web slots per source slot (so a shuffled
batch holds ratio / (1 + ratio) web frames in expectation). A web slot carries a query drawn
once per slot: speed ~ U[0, v_max], command ~ U{L, F, R}. The loop's forward on the batch,
under its usual photometric jitter, is the weak view: a web row whose weak-view quality
sigmoid(logit) exceeds `threshold` has its weak plan (detached) as the target of a second,
strong view of the same frame (larger jitter, noise and blur on top of the weak one), by L1.
The unsupervised term is averaged over the batch's web rows (zero when none is confident) and
added with weight `weight` to the supervised planner loss of the labelled rows.

Only the labelled source store and the unlabelled web store feed it: a web store with labels
or with rows of another dataset than "web" (a target domain) is refused. Single-process only:
the strong view's forward goes through the bare model, which DistributedDataParallel forbids.
"""
from __future__ import annotations

import math

import numpy as np
import torch
from torch.utils.data import Dataset

from selfd.data.dataset import SampleDataset
from selfd.data.schema import COMMANDS
from selfd.data.store import Store
from selfd.errors import SelfdError
from selfd.train.augment import photometric
from selfd.train.config import FixMatchConfig
from selfd.train.losses import planner_loss

WEB = "web"  # the dataset name the video adapter gives web frames


def check_stores(source: Store, web: Store) -> None:
    """Only a labelled source and unlabelled web frames; target-domain frames are refused."""
    if not source.labelled.all():
        raise SelfdError(f"{source.path}: the FixMatch source must be a labelled store")
    names = set(web.index["dataset"].unique())
    if web.labelled.any() or names != {WEB}:
        raise SelfdError(f"{web.path}: FixMatch's unlabelled frames must be web video (dataset 'web', no "
                         f"labels); this store holds {sorted(names)} with {int(web.labelled.sum())} labelled rows")


class FixMatchDataset(Dataset):
    """Source rows (labelled) then web slots (unlabelled, with a sampled query); see the module."""

    def __init__(self, source: Store, web: Store, cfg: FixMatchConfig):
        cfg.check()
        check_stores(source, web)
        self.source, self.web = SampleDataset(source), SampleDataset(web)
        n_src, n_web = len(source), len(web)
        self.labelled_slots = max(n_src, math.ceil(n_web / cfg.ratio))
        unlabelled = max(n_web, round(cfg.ratio * self.labelled_slots))
        rng = np.random.default_rng(cfg.seed)
        order = np.concatenate([rng.permutation(n_web) for _ in range(-(-unlabelled // n_web))])
        self.web_rows = order[:unlabelled]
        self.speeds = torch.from_numpy(rng.uniform(0.0, cfg.v_max, unlabelled).astype(np.float32))
        self.commands = torch.from_numpy(rng.integers(0, len(COMMANDS), unlabelled, dtype=np.int64))

    def __len__(self) -> int:
        return self.labelled_slots + len(self.web_rows)

    def __getitem__(self, j: int) -> dict:
        if j < self.labelled_slots:
            return self.source[j % len(self.source)]
        slot = j - self.labelled_slots
        item = self.web[int(self.web_rows[slot])]
        item["speed"], item["command"] = self.speeds[slot].clone(), self.commands[slot].clone()
        return item


def fixmatch_loss(model, out: dict, batch: dict, cfg: FixMatchConfig) -> tuple[torch.Tensor, dict]:
    """Supervised planner loss + weight * confident weak-to-strong L1 (see the module docstring)."""
    loss, stats = planner_loss(model, out, batch, cfg.supervised)
    device = out["waypoints"].device
    web = ~batch["labelled"].to(device)
    confident = web & (torch.sigmoid(out["quality_logit"].detach().float()) > cfg.threshold)
    unsup = out["waypoints"].new_zeros(())
    if confident.any():
        rows = confident.nonzero().flatten()
        # the loop reseeds the global generator every step: this seed is reproducible on resume
        seed = int(torch.randint(0, 2**62, (1,)).item())
        strong = photometric(batch["image"][rows], cfg.strong, seed)
        pred = model(strong, batch["speed"][rows].to(device), batch["command"][rows].to(device))["waypoints"]
        target = out["waypoints"][rows].detach()
        unsup = (pred - target).abs().mean((1, 2)).sum() / web.sum()
    total = loss + cfg.weight * unsup
    n_web = max(int(web.sum()), 1)
    stats.update(loss=total.item(), unsup_l1=unsup.item(), confident=int(confident.sum()) / n_web)
    return total, stats
