"""Pseudo-label an unlabelled store (paper Sec. 3.4; Table 2's rows), one registered labeler per
name (selfd/labelers/registry.py; docs/ARCHITECTURE.md, Pseudo-labelers):

  whatif_uniform  S queries per frame, speed ~ U[0, v_max], command ~ U{L, F, R}; the teacher's
                  plan for each query is a label ("what if" augmentation);
  whatif_prior    S queries per frame drawn from the labelled source set's (speed, command)s;
  no_whatif       one query per frame, its speed and command estimated by visual odometry from
                  the frame's video (frames whose video gives no VO track are dropped);
  vo              no teacher: the VO trajectory itself is the label, its command by the lateral
                  rule (frames whose horizon runs past the video's end are dropped).

The teacher's backbone runs once per frame and only its heads per query (`Planner.query`).
Quality filter: labels whose teacher quality sigma is below `quality_threshold` are dropped
(None = keep all); the manifest records the kept fraction. A seed fixes every draw.
"""
from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from tqdm import tqdm

from selfd.core.device import resolve_device
from selfd.core.input_size import check_input_size
from selfd.core.tracks import Horizon
from selfd.data.pseudo import PseudoLabels, label_table, write_pseudo_labels
from selfd.data.schema import DT
from selfd.data.store import Store
from selfd.errors import SelfdError
from selfd.labelers.config import LabelerConfig
from selfd.labelers.registry import Given, Labeler, labeler
from selfd.labelers.sampling import prior_queries, source_distribution, uniform_queries
from selfd.vo.frames import estimate_frames


def quality_filter(table: pd.DataFrame, threshold: float | None) -> pd.DataFrame:
    """The labels whose sigma >= threshold (all when threshold is None)."""
    if threshold is None:
        return table
    return table[table["sigma"].to_numpy() >= threshold].reset_index(drop=True)


def check_teacher(teacher, frames: Store, who: str = "teacher_labels") -> None:
    """A teacher planner that takes `frames` (their size and horizon K); who: what needs it."""
    if teacher is None:
        raise SelfdError(f"{who} needs a teacher planner")
    check_input_size(frames, teacher)
    k = teacher.cfg.k
    if k != frames.horizon:
        raise SelfdError(f"{frames.path}: frames have K={frames.horizon} waypoints but the teacher plans K={k}")


def teacher_labels(teacher, frames: Store, rows: np.ndarray, speeds: np.ndarray, commands: np.ndarray,
                   batch_size: int = 64, device: str = "cpu") -> tuple[np.ndarray, np.ndarray]:
    """The teacher's plans (n, S, K, 2) and sigmas (n, S) for queries (n, S) on frame rows (n,)."""
    check_teacher(teacher, frames)
    dev = resolve_device(device)
    n, s = speeds.shape
    waypoints = np.empty((n, s, frames.horizon, 2), np.float32)
    sigma = np.empty((n, s), np.float32)
    was_training = teacher.training
    teacher.to(dev).eval()
    try:
        with torch.inference_mode():
            for a in tqdm(range(0, n, batch_size), desc="pseudo-label", unit="batch", disable=None, leave=False):
                b = min(a + batch_size, n)
                images = torch.from_numpy(frames.images(rows[a:b])).permute(0, 3, 1, 2).to(dev)
                w, q = teacher.query(images, torch.from_numpy(speeds[a:b]).to(dev),
                                     torch.from_numpy(commands[a:b]).to(dev))
                waypoints[a:b], sigma[a:b] = w.float().cpu().numpy(), q.float().cpu().numpy()
    finally:
        teacher.train(was_training)
    return waypoints, sigma


class TeacherLabeler(Labeler):
    """A labeler whose labels are the teacher's plans for its (speed, command) queries."""

    needs_teacher = True

    def queries(self, frames: Store, given: Given) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Frame rows (n,) and their queries: speeds, commands (n, S)."""
        raise NotImplementedError

    def rng(self) -> np.random.Generator:
        return np.random.default_rng(self.cfg.seed)

    def label(self, frames: Store, given: Given, counts: dict) -> pd.DataFrame:
        rows, speeds, commands = self.queries(frames, given)
        waypoints, sigma = teacher_labels(given.teacher, frames, rows, speeds, commands, given.batch_size,
                                          given.device)
        n, s = speeds.shape
        return label_table(np.repeat(rows, s), np.tile(np.arange(s), n), speeds.ravel(), commands.ravel(),
                           waypoints.reshape(n * s, frames.horizon, 2), sigma.ravel())


@labeler("whatif_uniform")
class WhatIfUniform(TeacherLabeler):
    whatifs = True

    def queries(self, frames, given):
        rows = np.arange(len(frames), dtype=np.int64)
        return (rows, *uniform_queries(len(rows), self.cfg.queries, self.cfg.v_max, self.rng()))


@labeler("whatif_prior")
class WhatIfPrior(TeacherLabeler):
    needs_prior = True
    whatifs = True

    def queries(self, frames, given):
        rows = np.arange(len(frames), dtype=np.int64)
        return (rows, *prior_queries(len(rows), self.cfg.queries, given.prior, self.rng()))


@labeler("no_whatif")
class NoWhatIf(TeacherLabeler):
    needs_vo = True

    def queries(self, frames, given):
        est = given.vo
        ok = est.valid
        return est.rows[ok], est.speed[ok, None], est.command[ok, None]


@labeler("vo")
class VOTrajectory(Labeler):
    needs_vo = True

    def label(self, frames, given, counts):
        est = given.vo
        keep = est.valid & est.complete
        counts["no_future"] = int((est.valid & ~est.complete).sum())
        n = int(keep.sum())
        return label_table(est.rows[keep], np.zeros(n), est.speed[keep], est.command[keep],
                           est.waypoints[keep], np.full(n, np.nan))


def frame_estimates(frames: Store, cfg: LabelerConfig):
    """The VO estimates a needs_vo labeler labels from (the odometry stage computes them once
    for every labeler and seed: selfd/stages/odometry.py)."""
    return estimate_frames(frames, cfg.vo, Horizon(frames.horizon, DT, cfg.command_threshold), cfg.video_root)


def _given(kind: type[Labeler], cfg: LabelerConfig, teacher, frames: Store, prior, counts: dict,
           batch_size: int, device: str, vo=None) -> Given:
    """What `kind` declared it needs, checked and computed once (`vo`: given, or computed here)."""
    if kind.needs_teacher:
        check_teacher(teacher, frames, f"labeler {kind.name}")
    dist = None
    if kind.needs_prior:
        if prior is None:
            raise SelfdError(f"labeler {kind.name} needs prior= the labelled source store or its (speeds, commands)")
        dist = source_distribution(prior) if isinstance(prior, Store) else prior
    est = None
    if kind.needs_vo:
        est = frame_estimates(frames, cfg) if vo is None else vo
        if len(est.rows) != len(frames):
            raise SelfdError(f"{frames.path}: VO estimates of {len(est.rows)} frames for a store of {len(frames)}")
        counts["no_vo"] = int((~est.valid).sum())
    return Given(teacher if kind.needs_teacher else None, dist, est, batch_size, device)


def label(teacher, frames: Store, cfg: LabelerConfig, out_dir, batch_size: int = 64, device: str = "cpu",
          prior=None, teacher_key: str = "", vo=None) -> PseudoLabels:
    """Pseudo-label every frame of `frames` into a new set at out_dir with cfg's registered labeler
    (see the module docstring).

    teacher: a Planner (for a labeler that needs_teacher; None otherwise); prior: the labelled
    source Store or its (speeds, commands) arrays (needs_prior); teacher_key: recorded in the
    manifest (e.g. its stage key); vo: the frames' FrameEstimates by cfg's VO settings
    (needs_vo; computed here when None).
    """
    kind = cfg.check()
    counts: dict = {"frames": len(frames)}
    given = _given(kind, cfg, teacher, frames, prior, counts, batch_size, device, vo)
    table = kind(cfg).label(frames, given, counts)
    counts["labels_before_filter"] = len(table)
    table = quality_filter(table, cfg.quality_threshold)
    if table.empty:
        raise SelfdError(f"{frames.path}: labeler {cfg.name} left no pseudo-labels ({counts}, "
                         f"quality_threshold {cfg.quality_threshold})")
    return write_pseudo_labels(Path(out_dir), table, frames, labeler=asdict(cfg), teacher=teacher_key,
                               counts=counts)
