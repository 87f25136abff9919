"""What each report table is: its paper table, how runs map to its rows, metric conventions.

A report table is a grid: rows are the table's rows (the `row` tag of the runs; the dataset
for Table 7; the `hours` tag for the hours curve), columns are (target, subset, metric) from
the metric names `<target>/<subset>/<metric>` the runs log.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Layout:
    name: str                 # conf/table/<name>.yaml; MLflow experiment selfd/<name>
    label: str                # the paper's numbering
    paper_key: str            # key in paper_tables.yaml
    target: str = ""          # the target of paper rows that give numbers without one
    row_field: str = "row"    # which run field makes the rows: row | target | hours
    counts: bool = False      # numbers are counts: all logged metrics, no "best"
    title: str = ""           # where the paper has no table to take a title from


LAYOUTS = [
    Layout("architecture", "Table 1", "architecture", target="nuscenes_singapore"),
    Layout("pseudo_labeling", "Table 2", "pseudo_labeling"),
    Layout("harsh", "Table 3", "harsh"),
    Layout("initial_dataset", "Tables 4 and 8", "initial_dataset"),
    Layout("closed_loop", "Table 5", "closed_loop", target="town2"),
    Layout("iterations", "Table 6", "iterations"),
    Layout("harsh_statistics", "Table 7", "harsh_statistics", row_field="target", counts=True),
    Layout("hours", "Figure 7", "hours_scaling", row_field="hours",
           title="Error vs Hours of Pseudo-Labeled Web Video"),
]
BY_NAME = {layout.name: layout for layout in LAYOUTS}

DATASETS = ("nuscenes_boston", "nuscenes_singapore", "argoverse", "waymo")
DATASET_LABELS = {"nuscenes_boston": "nS-Boston", "nuscenes_singapore": "nS-Singapore",
                  "argoverse": "Argoverse", "waymo": "Waymo", "town1": "Town 1", "town2": "Town 2"}

LOWER_IS_BETTER = ("ade", "fde", "coll", "coll_per_10km")
HIGHER_IS_BETTER = ("sr", "rc")
METRIC_LABELS = {"ade": "ADE", "fde": "FDE", "coll": "Coll. %", "sr": "SR %", "rc": "RC %",
                 "coll_per_10km": "Coll./10 km", "total_scenes": "Total scenes",
                 "night_scenes": "Night scenes", "rainy_scenes": "Rainy scenes",
                 # Table 5's failed episodes by cause (counts per seed)
                 "collision": "collision", "off_route": "off route", "timeout": "timeout", "stuck": "stopped"}
METRIC_ORDER = list(METRIC_LABELS)
ROW_LABELS = {"blind": "Blind (speed + command regression, no image)"}  # rows the paper does not have


def better_sign(metric: str) -> int:
    """-1 where lower is better, +1 where higher is better, 0 where there is no better."""
    return -1 if metric in LOWER_IS_BETTER else 1 if metric in HIGHER_IS_BETTER else 0


def split_column(key: str) -> tuple[str, str]:
    """A paper column name -> (target, subset): "argoverse_rain" -> ("argoverse", "rain")."""
    for dataset in DATASETS:
        if key == dataset:
            return dataset, "all"
        if key.startswith(dataset + "_"):
            return dataset, key[len(dataset) + 1:]
    return key, "all"


def column_label(column: tuple[str, str, str], counts: bool = False) -> str:
    """(target, subset, metric) -> "Argoverse rain ADE"; counts tables name only the metric."""
    target, subset, metric = column
    name = METRIC_LABELS.get(metric, metric)
    if counts:
        return name if subset == "all" else f"{subset} {name}"
    parts = [DATASET_LABELS.get(target, target)] + ([subset] if subset != "all" else []) + [name]
    return " ".join(p for p in parts if p)


def row_label(value, layout: Layout) -> str:
    if layout.row_field == "hours":
        return f"{float(value):g} h"
    if layout.row_field == "target":
        return DATASET_LABELS.get(value, value)
    return ROW_LABELS.get(str(value), str(value))
