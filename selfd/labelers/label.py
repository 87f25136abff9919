"""Pseudo-label an unlabelled store (paper Sec. 3.4; Table 2's rows), one labeler per name:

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

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from tqdm import tqdm

from selfd.data.adapters.common import Horizon
from selfd.data.pseudo import PseudoLabels, label_table, write_pseudo_labels
from selfd.data.schema import DT
from selfd.data.store import Store
from selfd.errors import SelfdError
from selfd.labelers.sampling import prior_queries, source_distribution, uniform_queries
from selfd.train.ddp import resolve_device
from selfd.vo.frames import estimate_frames
from selfd.vo.odometry import VOConfig

LABELERS = ("whatif_uniform", "whatif_prior", "no_whatif", "vo")


@dataclass
class LabelerConfig:
    name: str = "whatif_uniform"  # one of LABELERS
    queries: int = 10  # S, what-if queries per frame (the paper does not give S)
    v_max: float = 12.0  # m/s, top of the uniform speed range (the sources drive at <= ~12 m/s)
    quality_threshold: float | None = None  # drop labels with sigma below this; None: off
    seed: int = 0
    command_threshold: float = 2.0  # metres, lateral rule for VO commands
    vo: VOConfig = field(default_factory=VOConfig)
    video_root: str | None = None  # the frames' video folder when the store's manifest can't say

    def check(self) -> None:
        if self.name not in LABELERS:
            raise SelfdError(f"unknown labeler {self.name!r}; expected one of {', '.join(LABELERS)}")
        if self.queries < 1 or not self.v_max > 0:
            raise SelfdError(f"labeler {self.name}: queries must be >= 1 and v_max > 0 "
                             f"(got {self.queries}, {self.v_max})")
        t = self.quality_threshold
        if t is not None and (self.name == "vo" or not 0.0 <= t <= 1.0):
            raise SelfdError(f"labeler {self.name}: quality_threshold {t} must be in [0, 1] and "
                             "needs a teacher's sigma (not the vo labeler)")


def quality_filter(table: pd.DataFrame, threshold: float | None) -> pd.DataFrame:
    """The labels whose sigma >= threshold (all when threshold is None)."""
    if threshold is None:
        return table
    return table[table["sigma"].to_numpy() >= threshold].reset_index(drop=True)


def _check_teacher(teacher, frames: Store) -> None:
    if teacher is None:
        raise SelfdError("what-if and no_whatif labelers need a teacher planner")
    size = tuple(getattr(getattr(teacher, "cfg", None), "image_size", (frames.width, frames.height)))
    k = getattr(getattr(teacher, "cfg", None), "k", frames.horizon)
    if size != (frames.width, frames.height) or k != frames.horizon:
        raise SelfdError(f"{frames.path}: frames are {frames.width}x{frames.height} with K={frames.horizon} "
                         f"but the teacher takes {size[0]}x{size[1]} with K={k}")


def teacher_labels(teacher, frames: Store, rows: np.ndarray, speeds: np.ndarray, commands: np.ndarray,
                   batch_size: int = 64, device: str = "cpu") -> tuple[np.ndarray, np.ndarray]:
    """The teacher's plans (n, S, K, 2) and sigmas (n, S) for queries (n, S) on frame rows (n,)."""
    _check_teacher(teacher, frames)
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


def _queries(frames: Store, cfg: LabelerConfig, prior, horizon: Horizon, counts: dict):
    """Frame rows (n,) and their queries: speeds, commands (n, S)."""
    rng = np.random.default_rng(cfg.seed)
    rows = np.arange(len(frames), dtype=np.int64)
    if cfg.name == "whatif_uniform":
        return (rows, *uniform_queries(len(rows), cfg.queries, cfg.v_max, rng))
    if cfg.name == "whatif_prior":
        if prior is None:
            raise SelfdError("labeler whatif_prior needs prior= the labelled source store or its (speeds, commands)")
        dist = source_distribution(prior) if isinstance(prior, Store) else prior
        return (rows, *prior_queries(len(rows), cfg.queries, dist, rng))
    est = estimate_frames(frames, cfg.vo, horizon, cfg.video_root)
    counts["no_vo"] = int((~est.valid).sum())
    ok = est.valid
    return est.rows[ok], est.speed[ok, None], est.command[ok, None]


def _vo_table(frames: Store, cfg: LabelerConfig, horizon: Horizon, counts: dict) -> pd.DataFrame:
    est = estimate_frames(frames, cfg.vo, horizon, cfg.video_root)
    keep = est.valid & est.complete
    counts.update(no_vo=int((~est.valid).sum()), no_future=int((est.valid & ~est.complete).sum()))
    n = int(keep.sum())
    return label_table(est.rows[keep], np.zeros(n), est.speed[keep], est.command[keep],
                       est.waypoints[keep], np.full(n, np.nan))


def label(teacher, frames: Store, cfg: LabelerConfig, out_dir, batch_size: int = 64, device: str = "cpu",
          prior=None, teacher_key: str = "") -> PseudoLabels:
    """Pseudo-label every frame of `frames` into a new set at out_dir (see the module docstring).

    teacher: a Planner (None for `vo`); prior: the labelled source Store or its (speeds, commands)
    arrays (`whatif_prior` only); teacher_key: recorded in the manifest (e.g. its stage key).
    """
    cfg.check()
    horizon = Horizon(frames.horizon, DT, cfg.command_threshold)
    counts: dict = {"frames": len(frames)}
    if cfg.name == "vo":
        table = _vo_table(frames, cfg, horizon, counts)
    else:
        rows, speeds, commands = _queries(frames, cfg, prior, horizon, counts)
        waypoints, sigma = teacher_labels(teacher, frames, rows, speeds, commands, batch_size, device)
        n, s = speeds.shape
        table = label_table(np.repeat(rows, s), np.tile(np.arange(s), n), speeds.ravel(), commands.ravel(),
                            waypoints.reshape(n * s, frames.horizon, 2), sigma.ravel())
    counts["labels_before_filter"] = len(table)
    table = quality_filter(table, cfg.quality_threshold)
    if table.empty:
        raise SelfdError(f"{frames.path}: labeler {cfg.name} left no pseudo-labels ({counts}, "
                         f"quality_threshold {cfg.quality_threshold})")
    return write_pseudo_labels(Path(out_dir), table, frames, labeler=asdict(cfg), teacher=teacher_key,
                               counts=counts)
