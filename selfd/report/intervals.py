"""Confidence intervals of a difference between two report cells (numpy only).

A cell's values are a (seeds, scenes) matrix with the frames behind each value. The scene
bootstrap resamples scenes (frames within a scene are correlated, so the scene is the unit)
and, with two or more seeds, seeds too; a mean is frame-weighted over scenes, then averaged
over seeds. Paired cells (the same eval scenes) share every draw; unpaired ones (different
datasets) are drawn independently. Without per-scene values, a t interval over the seeds'
paired differences; the paper's numbers are exact and compare as points.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DRAWS, RNG_SEED, LEVEL = 2000, 0, 0.95
# Student t 0.975 quantiles for 1..30 degrees of freedom (standard tables)
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
         2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
         2.052, 2.048, 2.045, 2.042)


@dataclass(frozen=True)
class Cell:
    """One row's values on one column: values and frames are (seeds, scenes); frames 0 = missing."""
    values: np.ndarray
    frames: np.ndarray


@dataclass(frozen=True)
class Interval:
    """a − b and a / b − 1 with 95 % bounds; se: the standard error of a − b (NaN: none)."""
    diff: float
    lo: float
    hi: float
    rel: float
    rel_lo: float
    rel_hi: float
    se: float
    method: str   # "scene bootstrap" | "t over seeds" | "point"


def t975(df: int) -> float:
    """The 0.975 quantile of Student's t (Cornish-Fisher beyond the table)."""
    if df <= len(_T975):
        return _T975[df - 1]
    z = 1.959964
    return z + (z ** 3 + z) / (4 * df) + (5 * z ** 5 + 16 * z ** 3 + 3 * z) / (96 * df ** 2)


def cell(values, frames) -> Cell:
    values, frames = np.asarray(values, np.float64), np.asarray(frames, np.float64)
    known = np.isfinite(values) & (frames > 0)
    return Cell(np.where(known, values, 0.0), np.where(known, frames, 0.0))


def counts(rng: np.random.Generator, n: int, draws: int) -> np.ndarray:
    """(draws, n): how often each of n units is drawn when resampling n with replacement."""
    return rng.multinomial(n, np.full(n, 1.0 / n), size=draws).astype(np.float64)


def means(c: Cell, seeds: np.ndarray, scenes: np.ndarray) -> np.ndarray:
    """(draws,) means of c under seed counts (draws, S) and scene counts (draws, C)."""
    num, den = scenes @ (c.frames * c.values).T, scenes @ c.frames.T     # (draws, S)
    per_seed = np.divide(num, den, out=np.zeros_like(num), where=den > 0)
    seeds = seeds * (den > 0)  # a seed none of whose drawn scenes has frames does not count
    return np.divide((seeds * per_seed).sum(1), seeds.sum(1), out=np.full(len(num), np.nan),
                     where=seeds.sum(1) > 0)


def _bounds(draws: np.ndarray) -> tuple[float, float]:
    draws = draws[np.isfinite(draws)]
    tail = 100 * (1 - LEVEL) / 2
    return tuple(float(q) for q in np.percentile(draws, [tail, 100 - tail])) if len(draws) else (math.nan,) * 2


def _draws(a: Cell, b: Cell, paired: bool, rng: np.random.Generator, draws: int) -> tuple:
    """(a's means, b's means) under `draws` resamplings of seeds and scenes, and their full-data means."""
    n_seeds = a.values.shape[0]
    one = np.ones((1, n_seeds))
    seeds = counts(rng, n_seeds, draws) if n_seeds > 1 else np.ones((draws, 1))
    scenes_a = counts(rng, a.values.shape[1], draws)
    scenes_b = scenes_a if paired else counts(rng, b.values.shape[1], draws)
    full = [means(c, one, np.ones((1, c.values.shape[1])))[0] for c in (a, b)]
    return means(a, seeds, scenes_a), means(b, seeds, scenes_b), *full


def bootstrap(a: Cell, b: Cell, paired: bool = True, draws: int = DRAWS, seed: int = RNG_SEED) -> Interval:
    """Scene bootstrap of a − b; a and b have the same seeds (rows) and, if paired, scenes (columns)."""
    ma, mb, fa, fb = _draws(a, b, paired, np.random.default_rng(seed), draws)
    with np.errstate(divide="ignore", invalid="ignore"):  # a zero base has no relative difference
        rel = ma / mb - 1
    return Interval(fa - fb, *_bounds(ma - mb), _rel(fa - fb, fb), *_bounds(rel),
                    float(np.nanstd(ma - mb, ddof=1)), "scene bootstrap")


def pooled(worlds: list[tuple[Cell, Cell, bool]], draws: int = DRAWS, seed: int = RNG_SEED) -> Interval:
    """a − b pooled over W world draws (the mean of the worlds' means), each (a, b, paired):
    worlds resampled, then seeds and scenes within each. A bootstrap over a handful of worlds is
    too narrow (its variance of a mean is (W − 1) / W of the truth and its tails are normal), so
    the interval is the estimate ± t(W − 1) × the bootstrap's standard error × sqrt(W / (W − 1))."""
    rng = np.random.default_rng(seed)
    per = [_draws(a, b, paired, rng, draws) for a, b, paired in worlds]
    w = counts(rng, len(per), draws)  # (draws, W)
    ma, mb = ((w * np.stack([p[i] for p in per], 1)).sum(1) / w.sum(1) for i in (0, 1))
    fa, fb = (float(np.mean([p[i] for p in per])) for i in (2, 3))
    n = len(per)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = ma / mb - 1
    half = t975(n - 1) * math.sqrt(n / (n - 1))
    se, se_rel = float(np.nanstd(ma - mb, ddof=1)), float(np.nanstd(rel, ddof=1))
    d, r = fa - fb, _rel(fa - fb, fb)
    return Interval(d, d - half * se, d + half * se, r, r - half * se_rel, r + half * se_rel, se, "world bootstrap")


def gap_closed(row: Cell, base: Cell, ceiling: Cell, draws: int = DRAWS, seed: int = RNG_SEED,
               sign: int = -1) -> tuple:
    """The share of the base-to-ceiling gap that `row` closes, (base − row) / (base − ceiling), with
    95 % bounds from one bootstrap of seeds and scenes shared by all three (paired cells); NaN
    where the ceiling is no better than the base (sign: −1 where lower is better, +1 higher)."""
    rng = np.random.default_rng(seed)
    n_seeds, n_scenes = base.values.shape
    seeds = counts(rng, n_seeds, draws) if n_seeds > 1 else np.ones((draws, 1))
    scenes = counts(rng, n_scenes, draws)
    one, every = np.ones((1, n_seeds)), np.ones((1, n_scenes))
    full = [means(c, one, every)[0] for c in (row, base, ceiling)]
    m = [means(c, seeds, scenes) for c in (row, base, ceiling)]
    if not sign * (full[2] - full[1]) > 0:
        return math.nan, math.nan, math.nan
    with np.errstate(divide="ignore", invalid="ignore"):
        share = (m[1] - m[0]) / (m[1] - m[2])
    return ((full[1] - full[0]) / (full[1] - full[2]), *_bounds(share))


def _rel(x: float, base: float) -> float:
    """x relative to base; NaN where the base is 0 (e.g. a collision rate of 0)."""
    return x / base if base else math.nan


def t_interval(values) -> tuple[float, float, float, float]:
    """(mean, lo, hi, se): the mean of values and its 95 % Student's t interval; NaN bounds and se
    with one value."""
    v = np.asarray(values, np.float64)
    mean = float(v.mean())
    if len(v) < 2:
        return mean, math.nan, math.nan, math.nan
    se = float(v.std(ddof=1) / math.sqrt(len(v)))
    half = t975(len(v) - 1) * se
    return mean, mean - half, mean + half, se


def over_seeds(a, b) -> Interval:
    """t interval of the mean paired difference of per-seed values a, b (S,); NaN bounds with one seed."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    base = float(b.mean())
    diff, lo, hi, se = t_interval(a - b)
    return Interval(diff, lo, hi, _rel(diff, base), _rel(lo, base), _rel(hi, base), se, "t over seeds")


def point(a: float, b: float) -> Interval:
    """Exact numbers (the paper's): the interval is the point itself."""
    rel = _rel(a - b, b)
    return Interval(a - b, a - b, a - b, rel, rel, rel, math.nan, "point")


def decide(lo: float, hi: float, threshold: float = 0.0) -> int:
    """+1 when [lo, hi] lies above threshold, -1 below, 0 when it covers it or is unknown."""
    if math.isnan(lo) or math.isnan(hi):
        return 0
    return 1 if lo > threshold else -1 if hi < threshold else 0


def gain(iv: Interval, sign: int) -> Interval:
    """The interval as a gain of a over b (positive: a better) for a metric with better_sign `sign`."""
    if sign > 0:
        return iv
    return Interval(-iv.diff, -iv.hi, -iv.lo, -iv.rel, -iv.rel_hi, -iv.rel_lo, iv.se, iv.method)
