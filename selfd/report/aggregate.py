"""Finished runs -> long metric values -> mean ± std over seeds per table cell."""
from __future__ import annotations

import math

import pandas as pd

from selfd.report.layouts import METRIC_LABELS, Layout

GROUP = ["profile", "data"]      # never averaged together: each gets its own table
LONG_COLUMNS = GROUP + ["row", "seed", "run_id", "target", "subset", "metric", "value"]
STAT_COLUMNS = GROUP + ["row", "target", "subset", "metric", "mean", "std", "n"]


CELL = ["tags.profile", "tags.data", "tags.row", "tags.seed"]  # what one report cell-value is


def latest_per_cell(runs: pd.DataFrame) -> pd.DataFrame:
    """One run per (profile, data, row, seed), the latest: a cell logged again (a rerun after
    the config's documentation or defaults changed gives it a new cell_key) counts once."""
    if runs.empty or not set(CELL) <= set(runs.columns):
        return runs
    keyed = runs[CELL].notna().all(axis=1)
    latest = runs[keyed].sort_values("start_time", kind="stable")
    latest = latest.drop_duplicates(CELL, keep="last")
    return pd.concat([latest, runs[~keyed]]).sort_values("start_time", kind="stable")


def _tag(run: pd.Series, name: str, default="unknown"):
    value = run.get(f"tags.{name}")
    return default if value is None or (isinstance(value, float) and math.isnan(value)) else value


def _row_key(run: pd.Series, layout: Layout, target: str):
    if layout.row_field == "target":
        return target
    if layout.row_field == "hours":
        return float(_tag(run, "hours", "nan"))
    return _tag(run, "row", run.get("run_name"))


def runs_to_long(runs: pd.DataFrame, layout: Layout) -> pd.DataFrame:
    """Every finite `<target>/<subset>/<metric>` value of every run, with its row and group.

    Tables other than counts keep only the metrics the report knows (ADE, FDE, Coll., ...).
    """
    out = []
    for _, run in latest_per_cell(runs).iterrows():
        for column, value in run.items():
            parts = column.split("/") if column.startswith("metrics.") else []
            if len(parts) != 3 or pd.isna(value):
                continue
            target, subset, metric = parts[0][len("metrics."):], parts[1], parts[2]
            if not layout.counts and metric not in METRIC_LABELS:
                continue
            row = _row_key(run, layout, target)
            if layout.row_field == "target":  # the dataset is the row, not part of the column
                target = ""
            out.append((_tag(run, "profile"), _tag(run, "data"), row,
                        _tag(run, "seed", ""), run["run_id"], target, subset, metric, float(value)))
    long = pd.DataFrame(out, columns=LONG_COLUMNS)
    return long[~(long["row"].map(lambda r: isinstance(r, float) and math.isnan(r)))]


def summarize(long: pd.DataFrame) -> pd.DataFrame:
    """mean, std (sample std over seeds; NaN with one seed) and n per group, row and column."""
    if long.empty:
        return pd.DataFrame(columns=STAT_COLUMNS)
    keys = GROUP + ["row", "target", "subset", "metric"]
    stats = long.groupby(keys, sort=False)["value"].agg(["mean", "std", "count"]).reset_index()
    return stats.rename(columns={"count": "n"})[STAT_COLUMNS]


def groups(runs: pd.DataFrame) -> list[tuple[str, str]]:
    """The (profile, data) pairs present in a table's runs."""
    if runs.empty:
        return []
    pairs = {(_tag(r, "profile"), _tag(r, "data")) for _, r in runs.iterrows()}
    return sorted(pairs)


def group_runs(runs: pd.DataFrame, profile: str, data: str) -> pd.DataFrame:
    mask = [(_tag(r, "profile"), _tag(r, "data")) == (profile, data) for _, r in runs.iterrows()]
    return latest_per_cell(runs[mask]) if len(runs) else runs
