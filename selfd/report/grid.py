"""One table's grid: rows x (target, subset, metric) columns, ours and the paper's per cell."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import pandas as pd

from selfd.report.layouts import METRIC_ORDER, better_sign
from selfd.report.table_conf import TableSpec


@dataclass
class Grid:
    rows: list                      # row keys, in display order
    columns: list[tuple[str, str, str]]
    ours: dict = field(default_factory=dict)    # (row, column) -> (mean, std, n)
    paper: dict = field(default_factory=dict)   # (row, column) -> value
    best: set = field(default_factory=set)      # (row, column) of the best of ours per column


def _ordered(values, first) -> list:
    """`first` (in its order) then the other values, sorted."""
    first = list(dict.fromkeys(first))
    rest = sorted(set(values) - set(first), key=lambda v: (isinstance(v, str), v))
    return first + rest


def _column_order(column: tuple[str, str, str]):
    target, subset, metric = column
    rank = METRIC_ORDER.index(metric) if metric in METRIC_ORDER else len(METRIC_ORDER)
    return target, subset != "all", subset, rank, metric


def mark_best(grid: Grid) -> set:
    """Per column, the rows whose mean is best (ties all marked); only with two or more values."""
    best = set()
    for column in grid.columns:
        sign = better_sign(column[2])
        means = {r: grid.ours[(r, column)][0] for r in grid.rows if (r, column) in grid.ours}
        if sign == 0 or len(means) < 2:
            continue
        top = max(sign * m for m in means.values())
        best |= {(r, column) for r, m in means.items() if math.isclose(sign * m, top, rel_tol=1e-12)}
    return best


def _columns_of(frame: pd.DataFrame) -> list[tuple[str, str, str]]:
    return list(dict.fromkeys(zip(frame["target"], frame["subset"], frame["metric"])))


def choose_columns(declared: list, paper: pd.DataFrame, stats: pd.DataFrame) -> list:
    """The table config's columns, then the paper's not among them; with neither, ours on "all"."""
    columns = list(dict.fromkeys(declared + _columns_of(paper)))
    if columns:
        return columns
    return sorted((c for c in _columns_of(stats) if c[1] == "all"), key=_column_order)


def build_grid(spec: TableSpec, stats: pd.DataFrame, paper: pd.DataFrame, rows: list, columns: list) -> Grid:
    """Rows: `rows` (the order of the config and the paper), then ours not among them."""
    row_order = sorted(stats["row"].unique()) if spec.row_field == "hours" else rows
    grid = Grid(rows=_ordered(list(stats["row"]), row_order), columns=columns)
    for r in paper.itertuples():
        grid.paper[(r.row, (r.target, r.subset, r.metric))] = r.value
    for s in stats.itertuples():
        grid.ours[(s.row, (s.target, s.subset, s.metric))] = (s.mean, s.std, int(s.n))
    grid.best = set() if spec.counts else mark_best(grid)
    return grid
