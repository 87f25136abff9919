"""A report table's numbers as claims read them, and the comparison of two of its cells.

A cell is (row, target, subset, metric). Runs of the two rows are matched by seed and, where
every matched run has per-scene values (the `scenes` column of the run table: {target:
{subset: {scene: {metric, "n"}}}}), by scene, with at least MIN_SCENES scenes; otherwise over
seeds only. See selfd.report.intervals for the statistics.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from selfd.report import intervals
from selfd.report.aggregate import runs_to_long
from selfd.report.layouts import column_label
from selfd.report.table_conf import TableSpec

MIN_SCENES = 10  # fewer scenes than this: a bootstrap over them is overconfident; use the seeds


@dataclass(frozen=True)
class TableData:
    """stats: summarize()'s (row, target, subset, metric, mean, std, n); long: runs_to_long()'s
    per-run values, None for exact numbers (the paper's); scenes: run_id -> per-scene values."""
    stats: pd.DataFrame
    long: pd.DataFrame | None = None
    scenes: dict = field(default_factory=dict)
    worlds: tuple = ()   # pooled over worlds (pooled_data): each world's TableData


def pooled_data(worlds: list[TableData]) -> TableData:
    """One TableData over several world draws: a cell's stats are the mean and std of the worlds'
    means (n: worlds), for the cells every world has; comparisons resample the worlds."""
    stats = pd.concat([w.stats for w in worlds], ignore_index=True)
    keys = ["row", "target", "subset", "metric"]
    agg = stats.groupby(keys, sort=False)["mean"].agg(["mean", "std", "count"]).reset_index()
    agg = agg[agg["count"] == len(worlds)].rename(columns={"count": "n"})
    long = pd.concat([w.long for w in worlds], ignore_index=True) if all(w.long is not None for w in worlds) else None
    return TableData(agg, long, {}, tuple(worlds))


def prefixed_rows(data: TableData, prefix: str) -> TableData:
    """The rows `<prefix>/<variant>` as `<variant>`, with the rows of no prefix (Tables 4/8: one
    table per labelled source, its ceilings every source's, but on the source's own val split,
    where the in-domain ceiling is the source's baseline itself); scenes are by run, kept whole."""
    def rows(df):
        if df is None:
            return None
        row = df["row"].astype(str)
        shared = ~row.str.contains("/") & (df["target"] != prefix)
        kept = df[row.str.startswith(f"{prefix}/") | shared].copy()
        kept["row"] = kept["row"].astype(str).str.removeprefix(f"{prefix}/")
        return kept.reset_index(drop=True)
    return TableData(rows(data.stats), rows(data.long), data.scenes,
                     tuple(prefixed_rows(w, prefix) for w in data.worlds))


def table_data(spec: TableSpec, stats: pd.DataFrame, runs: pd.DataFrame) -> TableData:
    scenes = runs["scenes"] if "scenes" in runs else [None] * len(runs)
    return TableData(stats, runs_to_long(runs, spec),
                     {r: s for r, s in zip(runs["run_id"], scenes) if isinstance(s, dict)})


@dataclass(frozen=True)
class Comparison:
    a: str            # "<row> <mean> ± <std>" as shown
    b: str
    where: str        # the column, e.g. "nS-Singapore ADE"
    interval: intervals.Interval
    note: str         # how it was measured, e.g. "5 seeds × 40 scenes" or "no per-scene data"


def stat(df: pd.DataFrame, row, metric: str, target: str, subset: str = "all"):
    hit = df[(df["row"] == row) & (df["target"] == target) & (df["subset"] == subset)
             & (df["metric"] == metric)]
    return None if hit.empty else tuple(hit.iloc[0][["mean", "std", "n"]])


def name(row) -> str:
    """A row as shown: hours rows (numbers) as "10 h"."""
    return f"{row:g} h" if isinstance(row, float) else str(row)


def show(row, s) -> str:
    spread = s[2] > 1 and not math.isnan(s[1])
    return f"{name(row)} {s[0]:.2f}" + (f" ± {s[1]:.2f}" if spread else "")


def seed_runs(long: pd.DataFrame, row, target: str, subset: str, metric: str) -> dict:
    hit = long[(long["row"] == row) & (long["target"] == target) & (long["subset"] == subset)
               & (long["metric"] == metric)]
    return {str(s): (r, v) for s, r, v in hit[["seed", "run_id", "value"]].itertuples(index=False)}


def _scene_values(data: TableData, run_id: str, target: str, subset: str, metric: str) -> dict | None:
    """{scene: (value, frames)} of one run, or None when it has no per-scene values there."""
    table = ((data.scenes.get(run_id) or {}).get(target) or {}).get(subset)
    if not table:
        return None
    return {str(k): (v.get(metric), v.get("n", 0)) for k, v in table.items()}


def _matrix(per_seed: list[dict], columns: list[str]) -> intervals.Cell:
    values = [[(s.get(c) or (None, 0))[0] for c in columns] for s in per_seed]
    frames = [[(s.get(c) or (None, 0))[1] for c in columns] for s in per_seed]
    return intervals.cell(np.array(values, dtype=np.float64), np.array(frames, dtype=np.float64))


def _scene_cells(scenes_a: list[dict], scenes_b: list[dict], paired: bool) -> tuple:
    """(cell a, cell b, the scenes compared): paired cells keep only scenes both rows have."""
    cols_a = sorted(set().union(*scenes_a))
    a = _matrix(scenes_a, cols_a)
    if not paired:
        return a, _matrix(scenes_b, sorted(set().union(*scenes_b))), a.values.shape[1]
    b = _matrix(scenes_b, cols_a)
    both = (a.frames > 0) & (b.frames > 0)  # compare only scenes both rows were evaluated on
    a, b = (intervals.Cell(c.values * both, c.frames * both) for c in (a, b))
    return a, b, int(both.any(0).sum())


@dataclass(frozen=True)
class Matched:
    """Two cells' runs matched by seed: their scene cells (None: no per-scene data, or too few
    scenes, `why`) or else their per-seed values."""
    seeds: list
    per_seed: tuple[list, list]
    cells: tuple | None
    scenes: int
    why: str


def _match(data: TableData, sides: tuple, metric: str, paired: bool) -> Matched:
    runs_a, runs_b = (seed_runs(data.long, r, t, sub, metric) for r, t, sub in sides)
    seeds = sorted(set(runs_a) & set(runs_b))
    values = ([runs_a[s][1] for s in seeds], [runs_b[s][1] for s in seeds])
    scenes = [[_scene_values(data, runs[s][0], t, sub, metric) for s in seeds]
              for runs, (_, t, sub) in zip((runs_a, runs_b), sides)]
    if not seeds or any(x is None for side in scenes for x in side):
        return Matched(seeds, values, None, 0, "no per-scene data")
    a, b, n = _scene_cells(*scenes, paired=paired)
    if n < MIN_SCENES:
        return Matched(seeds, values, None, n, f"{n} scene{'s' * (n != 1)}, too few to resample")
    return Matched(seeds, values, (a, b, paired), n, "")


def _seeds_note(m: Matched) -> str:
    return f"{len(m.seeds)} seed{'s' * (len(m.seeds) > 1)} × {m.scenes} scenes"


def compare(data: TableData, a: tuple, b: tuple, subset: str = "all", metric: str = "ade",
            subset_b: str | None = None, paired: bool | None = None) -> Comparison | None:
    """Cell a = (row, target) on `subset` against cell b on `subset_b` (default the same); None
    when either has no number. Scenes pair on the same target and subset, or where `paired`
    says the two targets hold the same scenes (a relit twin). Pooled data (`worlds`) compares
    in every world and resamples worlds (intervals.pooled)."""
    subset_b = subset_b or subset
    sa, sb = stat(data.stats, a[0], metric, a[1], subset), stat(data.stats, b[0], metric, b[1], subset_b)
    if sa is None or sb is None:
        return None
    where = column_label((a[1], subset, metric))
    same = (a[1], subset) == (b[1], subset_b)
    where += "" if same else f" vs {column_label((b[1], subset_b, metric))}"
    if data.long is None:
        return Comparison(show(a[0], sa), show(b[0], sb), where, intervals.point(sa[0], sb[0]), "")
    sides = ((a[0], a[1], subset), (b[0], b[1], subset_b))
    paired = same if paired is None else paired
    if data.worlds:
        return _pooled(data, sides, metric, paired, (show(a[0], sa), show(b[0], sb), where))
    m = _match(data, sides, metric, paired)
    if m.cells is not None:
        return Comparison(show(a[0], sa), show(b[0], sb), where, intervals.bootstrap(*m.cells), _seeds_note(m))
    # over seeds; with no paired seed, the means themselves (and no interval)
    iv = intervals.over_seeds(m.per_seed[0] or [sa[0]], m.per_seed[1] or [sb[0]])
    note = f"{len(m.seeds)} paired seed{'s' * (len(m.seeds) != 1)}, {m.why}"
    return Comparison(show(a[0], sa), show(b[0], sb), where, iv, note)


def _pooled(data: TableData, sides: tuple, metric: str, paired: bool, shown: tuple) -> Comparison | None:
    """The comparison pooled over the worlds that have both cells: worlds, then seeds, then
    scenes resampled where every world has per-scene data, else a t interval over the worlds'
    per-seed means."""
    matched = [m for w in data.worlds if (m := _match(w, sides, metric, paired)).seeds]
    if len(matched) < 2:
        return None
    if all(m.cells is not None for m in matched):
        iv, how = intervals.pooled([m.cells for m in matched]), "; ".join(_seeds_note(m) for m in matched)
    else:
        iv = intervals.over_seeds(*([float(np.mean(m.per_seed[i])) for m in matched] for i in (0, 1)))
        how = "world means"
    return Comparison(*shown, iv, f"{len(matched)} worlds: {how}")


def aligned_cells(data: TableData, rows: list, target: str, subset: str = "all",
                  metric: str = "ade") -> list[intervals.Cell] | None:
    """The cells of `rows` on one column over their common seeds and the scenes they all have
    (one evaluation set: frames of a scene another row lacks are dropped), or None without
    per-scene data for every run or with fewer than MIN_SCENES common scenes."""
    per_seed = [seed_runs(data.long, r, target, subset, metric) for r in rows]
    seeds = sorted(set.intersection(*(set(p) for p in per_seed)))
    scenes = [[_scene_values(data, p[s][0], target, subset, metric) for s in seeds] for p in per_seed]
    if not seeds or any(x is None for side in scenes for x in side):
        return None
    columns = sorted(set().union(*scenes[0]))
    cells = [_matrix(side, columns) for side in scenes]
    both = np.logical_and.reduce([c.frames > 0 for c in cells])
    if int(both.any(0).sum()) < MIN_SCENES:
        return None
    return [intervals.Cell(c.values * both, c.frames * both) for c in cells]


def describe(c: Comparison) -> str:
    """"<where>: a vs b, Δ −0.12 [−0.20, −0.04] (−10 % [−17, −3] %; <how>)"."""
    iv = c.interval
    head = f"{c.where}: {c.a} vs {c.b}, Δ {iv.diff:+.2f}"
    if iv.method == "point":
        return f"{head} ({100 * iv.rel:+.0f} %)"
    if math.isnan(iv.lo):
        return f"{head} ({100 * iv.rel:+.0f} %; no interval: {c.note})"
    return (f"{head} [{iv.lo:+.2f}, {iv.hi:+.2f}] ({100 * iv.rel:+.0f} % [{100 * iv.rel_lo:+.0f}, "
            f"{100 * iv.rel_hi:+.0f}] %; {c.note})")
