"""The hours-scaling curve (paper Fig. 7): error vs hours of pseudo-labeled web video."""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from selfd.errors import SelfdError
from selfd.report.aggregate import runs_to_long, summarize
from selfd.report.layouts import BY_NAME, DATASET_LABELS, METRIC_LABELS


def plot_hours_curve(runs: pd.DataFrame, path: str | Path, metrics=("ade", "fde"),
                     subset: str = "all") -> Path:
    """One panel per metric, one line per target; error bars: std over seeds. Runs carry an
    `hours` tag (those without one are left out). Returns the PNG's path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stats = summarize(runs_to_long(runs, BY_NAME["hours"]))
    stats = stats[(stats["subset"] == subset) & stats["metric"].isin(metrics)]
    if stats.empty:
        raise SelfdError(f"{path}: no runs with an hours tag and {'/'.join(metrics)} metrics to plot")
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.5 * len(metrics), 3.4), squeeze=False)
    for ax, metric in zip(axes[0], metrics):
        lines = stats[stats["metric"] == metric].groupby(["target", "profile", "data"])
        for (target, profile, data), curve in lines:
            curve = curve.sort_values("row")
            ax.errorbar(curve["row"], curve["mean"], yerr=curve["std"].fillna(0.0), marker="o",
                        capsize=3, label=f"{DATASET_LABELS.get(target, target)} ({profile}, {data})")
        ax.set_xlabel("hours of pseudo-labeled web video")
        ax.set_ylabel(f"{METRIC_LABELS.get(metric, metric)} (m)")
        ax.grid(alpha=0.3)
        if len(lines):
            ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
