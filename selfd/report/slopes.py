"""Fig. 7's log-linear fit: the error's change per decade of hours of web video (10x the video),
per target, with its 95 % interval (issue 28; docs/ARCHITECTURE.md "Fig. 7's fit").

Per seed, the least-squares slope of the metric on log10(hours) over the hours run in a range
(only the seeds that ran them all); the slope shown is the mean over seeds, its interval
Student's t over seeds (a seed's hours points share its teacher and the evaluation scenes, so
the seed is the unit). Pooled over world draws: each world's mean slope, t over worlds. Two
ranges: the paper's (its figure's 10-100 h) and every hours value run.
"""
from __future__ import annotations

import math
import statistics

import numpy as np
import pandas as pd

from selfd.report.intervals import t_interval
from selfd.report.layouts import DATASET_LABELS, METRIC_LABELS, md_section


def seed_slopes(long: pd.DataFrame, target: str, metric: str = "ade", subset: str = "all",
                low: float = 0.0, high: float = math.inf) -> list[float]:
    """Each seed's slope (metric per decade of hours) over the hours in [low, high] (two or more),
    for the seeds that ran every one of them: a seed short of the highest hours would fit another
    range."""
    df = long[(long["target"] == target) & (long["metric"] == metric) & (long["subset"] == subset)]
    hours = df["row"].astype(float)
    df = df.assign(hours=hours)[(hours >= low) & (hours <= high)]
    wanted, slopes = set(df["hours"]), []
    for _, runs in df.groupby("seed"):
        points = runs.groupby("hours")["value"].mean()
        if len(wanted) >= 2 and set(points.index) == wanted:
            slopes.append(float(np.polyfit(np.log10(points.index.to_numpy()), points.to_numpy(), 1)[0]))
    return slopes


def decade_slope(data, target: str, metric: str = "ade", subset: str = "all", low: float = 0.0,
                 high: float = math.inf) -> tuple[tuple[float, float, float], int, str] | None:
    """((slope, lo, hi), n, unit) of one target: over seeds, or over worlds for pooled data."""
    if data.worlds:
        per_world = [statistics.mean(s) for w in data.worlds
                     if w.long is not None and (s := seed_slopes(w.long, target, metric, subset, low, high))]
        return (t_interval(per_world)[:3], len(per_world), "worlds") if per_world else None
    if data.long is None:
        return None
    slopes = seed_slopes(data.long, target, metric, subset, low, high)
    return (t_interval(slopes)[:3], len(slopes), "seeds") if slopes else None


def _cell(fit, level: float | None) -> str:
    if fit is None:
        return "–"
    (slope, lo, hi), n, unit = fit
    bounds = "" if math.isnan(lo) else f" [{lo:+.3f}, {hi:+.3f}]"
    share = f" ({100 * slope / level:+.1f} %)" if level else ""
    return f"{slope:+.3f}{bounds}{share}, {n} {unit}"


def slopes_section(group: str, data, paper: tuple[float, float], metric: str = "ade") -> str:
    """Markdown of one group's per-decade slopes, or "" where its rows are not hours."""
    rows = set(data.stats["row"])
    if not rows or not all(isinstance(r, float) for r in rows):
        return ""
    low, high = paper
    stats = data.stats[(data.stats["metric"] == metric) & (data.stats["subset"] == "all")]
    body = []
    for target in sorted(set(stats["target"])):
        first = stats[(stats["target"] == target) & (stats["row"] == min(rows))]["mean"]
        level = float(first.iloc[0]) if len(first) else None
        body.append([DATASET_LABELS.get(target, target), _cell(decade_slope(data, target, metric), level),
                     _cell(decade_slope(data, target, metric, low=low, high=high), level)])
    run = sorted(rows)
    head = ["target", f"all hours run ({run[0]:g}-{run[-1]:g} h)", f"the paper's range ({low:g}-{high:g} h)"]
    label = METRIC_LABELS.get(metric, metric)
    return md_section(f"Log-linear fit ({group})",
                      f"{label} change per decade of hours (10× the web video, m; in brackets its 95 % interval; "
                      f"in parentheses relative to the {run[0]:g} h mean): the least-squares slope of {label} on "
                      "log10(hours) per seed, mean over seeds with a t interval (pooled: each world's mean, t over "
                      "worlds). Negative: more video, lower error.", head, body)
