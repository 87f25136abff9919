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

from selfd.report.curves import series_long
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


def seed_fit(long: pd.DataFrame, target: str, metric: str = "ade", subset: str = "all", low: float = 0.0,
               high: float = math.inf) -> tuple[tuple[float, float, float], int, str] | None:
    """((slope, lo, hi), n, "seeds"): the mean of seed_slopes with its t interval, or None."""
    slopes = seed_slopes(long, target, metric, subset, low, high)
    return (t_interval(slopes)[:3], len(slopes), "seeds") if slopes else None


def decade_slope(data, target: str, metric: str = "ade", subset: str = "all", low: float = 0.0,
                 high: float = math.inf) -> tuple[tuple[float, float, float], int, str] | None:
    """((slope, lo, hi), n, unit) of one target: over seeds, or over worlds for pooled data."""
    if data.worlds:
        per_world = [statistics.mean(s) for w in data.worlds
                     if w.long is not None and (s := seed_slopes(w.long, target, metric, subset, low, high))]
        return (t_interval(per_world)[:3], len(per_world), "worlds") if per_world else None
    return None if data.long is None else seed_fit(data.long, target, metric, subset, low, high)


def _level(long: pd.DataFrame, target: str, metric: str = "ade", subset: str = "all") -> float | None:
    """The mean over seeds at the fewest hours (what a slope is relative to)."""
    df = long[(long["target"] == target) & (long["metric"] == metric) & (long["subset"] == subset)]
    if df.empty:
        return None
    hours = df["row"].astype(float)
    return float(df[hours == hours.min()]["value"].mean())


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


def series_slopes_section(runs: pd.DataFrame, series: str, metric: str = "ade") -> str:
    """Markdown of the per-decade slope of each target for each value of the run tag `series`
    (the capacity table's backbones), one table per (profile, data) group; "" without runs."""
    if runs.empty or f"tags.{series}" not in runs:
        return ""
    long = series_long(runs, series)
    long = long[(long["metric"] == metric) & (long["subset"] == "all")]
    out, label = [], METRIC_LABELS.get(metric, metric)
    for (profile, data), group in long.groupby(["profile", "data"], sort=True):
        values = sorted(set(group["series"]))
        parts = {v: group[group["series"] == v] for v in values}
        body = [[DATASET_LABELS.get(t, t)] + [_cell(seed_fit(parts[v], t, metric), _level(parts[v], t, metric))
                                              for v in values] for t in sorted(set(group["target"]))]
        hours = sorted(set(group["row"].astype(float)))
        out.append(md_section(
            f"Log-linear fit per {series} ({profile}, {data})",
            f"{label} change per decade of hours (10× the web video, m; in brackets its 95 % interval; in "
            f"parentheses relative to that {series}'s {hours[0]:g} h mean) over {hours[0]:g}-{hours[-1]:g} h: the "
            f"least-squares slope of {label} on log10(hours) per seed, mean over seeds with a t interval.",
            ["target", *values], body))
    return "".join("\n" + text for text in out)
