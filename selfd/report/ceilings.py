"""A table's ceilings section: how far a method could go on each target, and how much of that way
each row goes (issue 27).

Ceilings are rows named in CEILINGS: `oracle_target` (the planner trained on the target's own
labelled train split) and `truth_web` (SelfD with the web clips' true labels). For each ceiling
and target: the headroom, the baseline's ADE above the ceiling's (relative), and every other row's
share of the baseline-to-ceiling gap closed, (baseline − row) / (baseline − ceiling), with its 95 %
interval (one bootstrap of seeds and scenes shared by the three rows). A table whose claims read
another metric (Table 5: success rate, in points) is measured on it; there the `expert` (the
world's own driver on the same routes) is the suite's upper bound beside the in-domain ceiling.
"""
from __future__ import annotations

import math

import pandas as pd

from selfd.report.claims import (CEILINGS, EXPERT, POINT_METRICS, TABLE_CLAIMS, TARGETS, is_control, own_targets,
                                 source_groups, table_baseline)
from selfd.report.intervals import gap_closed
from selfd.report.layouts import DATASET_LABELS, METRIC_LABELS, better_sign
from selfd.report.paired import TableData, aligned_cells, name, stat

WHAT = {"oracle_target": "what a planner of this size and budget reaches with the target's own labels (oracle_target)",
        "truth_web": "what it reaches with perfect web labels (truth_web)",
        EXPERT: "the world's expert driving the same routes (expert)"}


def _metric(table: str) -> tuple[str, str]:
    """The metric a table's ceilings are measured on (its claims'; ADE by default) and its subset."""
    entry = TABLE_CLAIMS.get(table)
    return (entry.metric, entry.subset) if entry else ("ade", "all")


def _share(data: TableData, row, base, ceiling, target: str, metric: str = "ade", subset: str = "all") -> str:
    cells = aligned_cells(data, [row, base, ceiling], target, subset, metric)
    if cells is None:
        return "–"
    share, lo, hi = gap_closed(*cells, sign=better_sign(metric))
    if math.isnan(share):
        return "no gap"
    return f"{100 * share:+.0f} % [{100 * lo:+.0f}, {100 * hi:+.0f}]"


def ceilings_section(table: str, group: str, data: TableData) -> str:
    """Markdown of one group's ceilings, or "" where it has no ceiling row beside its baseline."""
    base, (metric, subset) = table_baseline(table), _metric(table)
    rows = set(data.stats["row"])
    found = [c for c in CEILINGS if c in rows]
    if base not in rows or not found or data.long is None:
        return ""
    label = METRIC_LABELS.get(metric, metric) + ("" if subset == "all" else f" ({subset})")
    lines = [f"### Ceilings ({group})", "",
             "How far the baseline is from " + " or ".join(WHAT[c] for c in found) + ", and each row's share of that gap "
             f"closed: ({name(base)} − row) / ({name(base)} − ceiling) on {label}, 95 % interval over seeds and "
             "scenes. 100 % reaches the ceiling; below 0 is worse than the baseline.", ""]
    others = sorted((r for r in rows if r != base and not is_control(r)), key=str)
    for ceiling in found:
        targets = own_targets(data, (base, ceiling), subset, metric)
        head = [f"{ceiling}: headroom"] + [_headroom(data, base, ceiling, t, metric, subset) for t in targets]
        body = [[name(r)] + [_share(data, r, base, ceiling, t, metric, subset) for t in targets] for r in others]
        frame = pd.DataFrame([head] + body, columns=["row"] + [DATASET_LABELS.get(t, t) for t in targets])
        lines += [frame.to_markdown(index=False, disable_numparse=True), ""]
    return "\n".join(lines)


def _headroom(data: TableData, base, ceiling, target: str, metric: str = "ade", subset: str = "all",
              short: bool = False) -> str:
    """"1.15 → 1.01 (−12 %)" (short: "−12 %"); rates (SR, RC) as their gap in points."""
    b, c = stat(data.stats, base, metric, target, subset), stat(data.stats, ceiling, metric, target, subset)
    rate = metric in POINT_METRICS
    gap = f"{c[0] - b[0]:+.1f} points" if rate else f"{100 * (c[0] / b[0] - 1):+.0f} %"
    digits = 1 if rate else 2
    return gap if short else f"{b[0]:.{digits}f} → {c[0]:.{digits}f} ({gap})"


def headroom_line(table: str, data: TableData) -> str:
    """"headroom to oracle_target: nS-Singapore −12 %, ...": how far below the baseline each
    ceiling lies on the table's targets ("" without one); a per-source table's per source."""
    base, (metric, subset) = table_baseline(table), _metric(table)
    parts = []
    for group, part in source_groups(table, "", data):
        rows, where = set(part.stats["row"]), group.lstrip(" ·")  # "source X", or "" for a whole table
        for ceiling in (c for c in CEILINGS if c in rows and base in rows):
            targets = [t for t in own_targets(part, (base, ceiling), subset, metric) if t in TARGETS or metric != "ade"]
            cells = ", ".join(f"{DATASET_LABELS.get(t, t)} {_headroom(part, base, ceiling, t, metric, subset, True)}"
                              for t in targets)
            label = f"headroom to {ceiling} ({METRIC_LABELS.get(metric, metric)})"
            parts += [(f"{where}: " if where else "") + f"{label}: {cells}"] if cells else []
    return "; ".join(parts)
