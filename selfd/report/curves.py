"""The hours-scaling curve (paper Fig. 7): error vs hours of pseudo-labeled web video; the figure
of a table whose spec says `figure: {kind: hours_curve}` (its rows: the runs' hours tags)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from selfd.errors import SelfdError
from selfd.report.aggregate import REPORT_ROW, runs_to_long, summarize
from selfd.report.layouts import DATASET_LABELS, METRIC_LABELS
from selfd.report.paper import load_paper
from selfd.report.table_conf import TableSpec, project_specs

_MARKERS, _LINES = "osD^v", ("-", "--", ":", "-.")  # per (profile, data) group: e.g. world draws
_DODGE = 0.025  # log10 units between the lines' points at one hours value: error bars side by side
BY_HOURS = TableSpec("hours curve", row_field="hours")  # a curve's points: the runs' hours tags


def paper_hours(spec: TableSpec | None = None, paper: dict | None = None) -> tuple[float, float]:
    """The hours range of the paper's figure (paper_tables.yaml) of the table `spec`, by default
    the project's paper table whose figure is the hours curve (Fig. 7)."""
    if spec is None:
        spec = next((s for s in project_specs() if s.figure and s.figure.kind == "hours_curve" and s.paper_key),
                    BY_HOURS)
    entry = ((load_paper() if paper is None else paper).get(spec.paper_key) or {}).get("hours")
    if not entry:
        raise SelfdError(f"{spec.path or spec.name}: the paper's tables give no hours range under "
                         f"{spec.paper_key!r} (paper_tables.yaml)")
    low, high = entry
    return float(low), float(high)


def hours_axis(ax, hours: list[float], paper: tuple[float, float] | tuple[()]) -> None:
    """Log x axis: ticks at the hours run only, the paper's range (where given) shaded, both in view."""
    from matplotlib.ticker import FixedLocator, NullLocator
    ax.set_xscale("log")
    if paper:
        ax.axvspan(*paper, color="0.85", alpha=0.5, lw=0, zorder=0, label=f"paper's range ({paper[0]:g}-{paper[1]:g} h)")
    ax.set_xlim(min(hours + list(paper[:1])) / 1.4, max(hours + list(paper[1:])) * 1.4)
    ax.xaxis.set_major_locator(FixedLocator(hours))
    ax.xaxis.set_minor_locator(NullLocator())
    ax.set_xticklabels([f"{h:g}" for h in hours])
    ax.set_xlabel("hours of pseudo-labeled web video (log scale)")


def _fit_line(ax, hours: np.ndarray, means: np.ndarray, colour: str) -> None:
    """The log-linear fit of one line's means over seeds on log10 hours, wide and faint behind
    the points (the report's fit section fits per seed, over the seeds that ran every hours value:
    the same slope where every seed ran them all)."""
    if len(hours) < 2:
        return
    slope, level = np.polyfit(np.log10(hours), means, 1)
    x = np.array([hours.min(), hours.max()])
    ax.plot(x, level + slope * np.log10(x), color=colour, lw=4, alpha=0.25, solid_capstyle="round", zorder=1)


def series_long(runs: pd.DataFrame, series: str = "") -> pd.DataFrame:
    """runs_to_long with the hours as rows and a `series` column: each run's value of the tag
    `series` ("" without one). A variant of a named row (its REPORT_ROW is not its row) is left
    out: its config is not the line's."""
    if REPORT_ROW in runs and "tags.row" in runs:
        runs = runs[runs[REPORT_ROW].isna() | (runs[REPORT_ROW] == runs["tags.row"])]
    long = runs_to_long(runs, BY_HOURS)
    if not series:
        return long.assign(series="")
    column = f"tags.{series}"
    if column not in runs:
        raise SelfdError(f"no runs with a {series} tag to draw as lines")
    return long.assign(series=long["run_id"].map(runs.set_index("run_id")[column]).fillna("unknown"))


def _series_stats(long: pd.DataFrame) -> pd.DataFrame:
    """summarize per series value, with the `series` column kept."""
    parts = [summarize(part).assign(series=value) for value, part in long.groupby("series", sort=True)]
    return pd.concat(parts, ignore_index=True) if parts else summarize(long).assign(series="")


def _legend_names(groups: list[tuple]) -> tuple[dict[tuple, str], str]:
    """Each line group's (profile, data, series) label without the parts every group shares,
    and those shared parts (the legend's title)."""
    shared = [i for i in range(len(groups[0])) if len({g[i] for g in groups}) == 1]
    names = {g: ", ".join(v for i, v in enumerate(g) if i not in shared and v) for g in groups}
    return names, ", ".join(groups[0][i] for i in shared if groups[0][i])


def hours_figure(runs: pd.DataFrame, metrics=("ade", "fde"), subset: str = "all",
                 paper: tuple[float, float] | tuple[()] | None = None, series: str = ""):
    """The figure: one panel per metric, one line per target (and per value of the run tag
    `series`, where given: the capacity curve's backbones), error bars the std over seeds, each
    line's log-linear fit behind it; one legend, below the panels (never over the data), titled
    with what every line shares. `paper`: the range shaded (default: Fig. 7's; () for none)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stats = _series_stats(series_long(runs, series))
    stats = stats[(stats["subset"] == subset) & stats["metric"].isin(metrics)]
    if stats.empty:
        raise SelfdError(f"no runs with an hours tag and {'/'.join(metrics)} metrics to plot")
    hours = sorted(float(h) for h in stats["row"].unique())
    groups = sorted(set(stats[["profile", "data", "series"]].itertuples(index=False, name=None)))
    names, shared = _legend_names(groups)  # one naming for every panel: a line's marker is its group's
    # constrained layout puts the legend below the panels, in the height added for its rows (below)
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.5 * len(metrics), 3.2), squeeze=False, layout="constrained")
    for ax, metric in zip(axes[0], metrics):
        lines = list(stats[stats["metric"] == metric].groupby(["target", "profile", "data", "series"]))
        targets = sorted({t for (t, *_), _ in lines})
        for i, ((target, *group), curve) in enumerate(lines):
            curve = curve.sort_values("row")
            x = curve["row"].to_numpy(float) * 10 ** (_DODGE * (i - (len(lines) - 1) / 2))
            g = groups.index(tuple(group))  # a target's colour; a group's (world's, series') marker and line
            colour = f"C{targets.index(target)}"
            ax.errorbar(x, curve["mean"], yerr=curve["std"].fillna(0.0), marker=_MARKERS[g % len(_MARKERS)],
                        ls=_LINES[g % len(_LINES)], color=colour, ms=4, capsize=3,
                        label=DATASET_LABELS.get(target, target) + (f" ({n})" if (n := names[tuple(group)]) else ""))
            _fit_line(ax, curve["row"].to_numpy(float), curve["mean"].to_numpy(float), colour)
        hours_axis(ax, hours, paper_hours() if paper is None else paper)
        ax.set_ylabel(f"{METRIC_LABELS.get(metric, metric)} (m)")
        ax.grid(alpha=0.3, which="major")
    handles, labels = axes[0][0].get_legend_handles_labels()
    last = sorted(range(len(labels)), key=lambda i: labels[i].startswith("paper's range"))  # the lines, then the range
    handles, labels = [handles[i] for i in last], [labels[i] for i in last]
    ncol = 4 if len(labels) <= 4 else 3
    fig.set_figheight(3.2 + 0.2 * (int(np.ceil(len(labels) / ncol)) + bool(shared)))
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), ncol), fontsize=8,
               frameon=False, title=shared or None, title_fontsize=8)
    return fig


def plot_hours_curve(runs: pd.DataFrame, path: str | Path, metrics=("ade", "fde"), subset: str = "all",
                     paper: tuple[float, float] | tuple[()] | None = None, series: str = "") -> Path:
    """hours_figure as a PNG at `path` (runs without an hours tag are left out); returns the path."""
    import matplotlib.pyplot as plt
    try:
        fig = hours_figure(runs, metrics, subset, paper, series)
    except SelfdError as e:
        raise SelfdError(f"{path}: {e}") from None
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
