"""Table 5's failures section: where and how each row's episodes fail, and whether it stands
where the expert stands (issue 30).

From the closed_loop stage's metrics (selfd/evaluate/closed_loop.py): the failed episodes per
seed by how they ended (what a collision hit, leaving the route, the timeout, standing for
episode.max_stopped_s) and by where the ego was when they ended (closed_loop.SITUATIONS: at a
junction, behind a lead vehicle, on a free road), and the share of each situation's time the
ego stood still. The expert row is the reference for standing: a planner that stands far more
than the expert behind a lead or at a junction is over-cautious there, one that stands less
runs into what the expert waits for.
"""
from __future__ import annotations

import pandas as pd

from selfd.evaluate.closed_loop import FAILURES, SITUATIONS
from selfd.report.layouts import METRIC_LABELS
from selfd.report.paired import TableData, name, stat
from selfd.report.table_conf import load_table_conf

WHERE = tuple(f"failed_{s}" for s in SITUATIONS)
STANDING = tuple(f"stopped_{s}" for s in SITUATIONS)


def _cell(data: TableData, row, target: str, metric: str) -> str:
    s = stat(data.stats, row, metric, target, "all")
    return "–" if s is None else f"{s[0]:.1f}"


def failures_section(table: str, group: str, data: TableData, target: str = "town2") -> str:
    """Markdown of one group's failure breakdown, or "" where its runs do not record one."""
    metrics = set(data.stats["metric"])
    if not set(WHERE) <= metrics:
        return ""
    found = set(data.stats[data.stats["metric"] == "failed_junction"]["row"])
    rows = [r for r in load_table_conf(table).get("rows") or {} if r in found] or sorted(found, key=str)
    lines = [f"### Where episodes fail ({group})", "",
             "Failed episodes per seed (mean over seeds, all weathers) by how they ended and by where the ego was "
             "then (junction: from 10 m before an intersection to its exit; lead: a moving vehicle within 20 m "
             "ahead in the lane; free road: neither), and the share of the time in each situation the ego stood "
             "(speed < 0.5 m/s) beside the expert's. The first failed episode of each kind is drawn from above "
             "in the row's strip (Recorded episodes).", ""]
    for title, group_metrics in (("How", FAILURES), ("Where", WHERE), ("Standing", STANDING)):
        head = ["row"] + [METRIC_LABELS.get(m, m) for m in group_metrics]
        body = [[name(r)] + [_cell(data, r, target, m) for m in group_metrics] for r in rows]
        lines += [f"{title}:", "", pd.DataFrame(body, columns=head).to_markdown(index=False, disable_numparse=True), ""]
    return "\n".join(lines)
