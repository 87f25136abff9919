"""`make report`: every table of one profile from its runs -> <table>.md, .tex, figures and
index.md with the claims. The runs are the committed exports (reports/runs/<profile>/<table>.jsonl)
and the MLflow database when there is one, merged by run_id (never the cache).

Reports are never lost: the default profile writes reports/, another profile reports/<profile>/
(only when asked); a table with no runs of the profile keeps its files, and its figure and index
lines, as they were.
"""
from __future__ import annotations

from itertools import groupby
from pathlib import Path

import pandas as pd

from selfd.atomic import atomic_write

from selfd.report.aggregate import resolve_variants
from selfd.report.claims import CLAIMS, NOT_RUN, Claim, Verdict, judge, resolution, table_groups
from selfd.report.curves import plot_hours_curve
from selfd.report.episodes import closed_loop_records
from selfd.report.layouts import LAYOUTS
from selfd.report.paper import load_paper
from selfd.report.table_conf import TABLE_DIR, load_table_conf
from selfd.report.tables import TableReport, table_report
from selfd.errors import SelfdError
from selfd.tracking import fetch_artifact
from selfd.tracking.export import check_folder, read_exports
from selfd.tracking.reader import records_frame, run_records

DEFAULT_PROFILE = "laptop"  # conf/config.yaml's default profile: its reports are reports/<table>.*
HOURS_FIGURE = "hours.png"
WHATIF_FIGURE = "whatif.png"  # Fig. 3, logged by the label stage's cells (selfd/stages/label.py)
WHATIF_SOURCE = ("pseudo_labeling", "finetuned_whatif_uniform")  # the run it is taken from
INDEX = "index.md"


def write_text(path: Path, text: str) -> Path:
    """Write atomically: a reader never sees half a report."""
    with atomic_write(path) as f:
        f.write(text if text.endswith("\n") else text + "\n")
    return path


def profile_dir(out: str | Path, profile: str) -> Path:
    """Where a profile's report goes: `out` for the default profile, out/<profile> otherwise."""
    return Path(out) if profile == DEFAULT_PROFILE else Path(out) / profile


def table_runs(uri: str, runs_dir: str | Path, table: str, profile: str) -> tuple[pd.DataFrame, set[str]]:
    """The FINISHED runs of `profile` of a table, from the database and the exports (the
    database's copy wins on a run_id in both), and the ids of those in the database."""
    db = run_records(uri, table)
    ids = {r["run_id"] for r in db}
    records = db + [r for r in read_exports(runs_dir, table) if r["run_id"] not in ids]
    mine = [r for r in records if r["tags"].get("profile", "unknown") == profile]
    return records_frame(mine), ids


def whatif_figure(uri: str, runs: pd.DataFrame, out: Path) -> Path | None:
    """reports/whatif.png from the latest what-if-uniform run that logged one (seed order)."""
    if runs.empty or "tags.row" not in runs:
        return None
    picked = runs[runs["tags.row"] == WHATIF_SOURCE[1]].sort_values("start_time", ascending=False)
    for run_id in picked["run_id"]:
        if (path := fetch_artifact(uri, run_id, WHATIF_FIGURE, out / WHATIF_FIGURE)) is not None:
            return path
    return None


def _replace_figure(path: Path, make) -> tuple[Path | None, bool]:
    """`make()` draws the figure (None: the runs have none); a stale one is removed."""
    if (drawn := make()) is None:
        path.unlink(missing_ok=True)
    return drawn, drawn is not None


def table_figure(layout, uri: str, runs: pd.DataFrame, db_ids: set[str], out: Path) -> tuple[Path | None, bool]:
    """The figure of a regenerated table (hours curve, what-if figure) or None, and whether it
    was written now. The what-if figure lives in MLflow only: with none of the table's runs in
    the database, the one there is kept."""
    if layout.name == "hours":
        def curve():
            try:
                return plot_hours_curve(resolve_variants(runs, layout)[0], out / HOURS_FIGURE)
            except SelfdError:  # no run with an hours tag
                return None
        return _replace_figure(out / HOURS_FIGURE, curve)
    if layout.name == WHATIF_SOURCE[0]:
        in_db = runs[runs["run_id"].isin(db_ids)]
        if in_db.empty:
            return (out / WHATIF_FIGURE if (out / WHATIF_FIGURE).is_file() else None), False
        return _replace_figure(out / WHATIF_FIGURE, lambda: whatif_figure(uri, in_db, out))
    return None, False


def evaluate_claims(reports: dict[str, TableReport], claims=CLAIMS) -> list[tuple[Claim, str, Verdict]]:
    """(claim, "profile, data" or "", verdict) for each claim and each group its table has, table
    by table in the order of `claims`; a table's image gate gates its other claims (claims.judge)."""
    results = []
    for table in dict.fromkeys(c.table for c in claims):
        mine = [c for c in claims if c.table == table]
        report = reports.get(table)
        if report is None or not report.stats:
            results += [(c, "", Verdict(NOT_RUN, f"no runs of table {table}")) for c in mine]
            continue
        for group, data in table_groups(report):
            results += [(c, group, v) for c, v in zip(mine, judge(mine, data))]
    return results


def kept_lines(old_index: str, report: TableReport) -> list[str]:
    """A kept table's lines of the earlier index.md: its table line, then its claim lines."""
    label, name = report.layout.label, report.layout.name
    lines = old_index.splitlines()
    table = [line for line in lines if line.startswith(f"- [{label}: ")]
    claims = [line for line in lines if line.startswith(f"- {label}: ")]
    return (table or [f"- [{label}: {report.title}]({name}.md) ([LaTeX]({name}.tex)): kept"]) + claims


def index_text(source: str, reports: dict[str, TableReport], verdicts, figures: set[str],
               kept: dict[str, list[str]] | None = None) -> str:
    kept = kept or {}
    lines = ["# SelfD reproduction: report", "",
             f"Generated by `python -m selfd.report` from {source}. Every cell reads ours (paper).", "",
             "## Tables", ""]
    for name, r in reports.items():
        if name in kept:
            lines.append(kept[name][0])
            continue
        groups = "; ".join(f"profile {p}, data {d}" for p, d in r.stats)
        state = f"{r.runs} runs ({groups})" if r.runs else "no runs yet"
        extra = f", [curve]({HOURS_FIGURE})" if name == "hours" and HOURS_FIGURE in figures else ""
        if name == WHATIF_SOURCE[0] and WHATIF_FIGURE in figures:
            extra += f", [what-if pseudo-labels (Fig. 3)]({WHATIF_FIGURE})"
        lines.append(f"- [{r.layout.label}: {r.title}]({name}.md) ([LaTeX]({name}.tex){extra}): {state}")
    if kept:
        lines += ["", "Kept from an earlier build (this one has no runs of their profile): "
                  + ", ".join(reports[n].layout.label for n in kept) + "."]
    lines += ["", "## Claims", "", "Whether each of the paper's claims holds on these runs (means over seeds "
              "± std; Δ: the effect with its 95 % interval, from a bootstrap over eval scenes matched by seed "
              "and scene). It holds or does not hold when the interval lies on one side, else it is unresolved.", ""]
    for table, rows in groupby(verdicts, key=lambda v: v[0].table):
        report = reports.get(table)
        label = report.layout.label if report else table
        for claim, group, verdict in rows:
            why, where = (f" ({verdict.reason})" if verdict.reason else ""), (f" ({group})" if group else "")
            lines.append(f"- {label}: {claim.text}: **{verdict.status}**{why}{where}. {verdict.evidence}")
        lines += [f"- {label}: smallest resolvable difference ({group}): {text}"
                  for group, data in (table_groups(report) if report else []) if (text := resolution(table, data))]
    lines += [line for name in kept for line in kept[name][1:]]
    return "\n".join(lines)


def _source(uri: str, runs_dir: Path, profile: str) -> str:
    return (f"the runs of profile `{profile}` exported to `{runs_dir}` and the MLflow runs at `{uri}` "
            f"(browse them with `mlflow ui --backend-store-uri {uri}`)")


def other_profiles(out: Path) -> str:
    """Links to the other profiles' reports (reports/<profile>/index.md), after the default's."""
    found = sorted(p.parent.name for p in out.glob(f"*/{INDEX}"))
    return "".join(["\n\n## Other profiles\n\n"] + [f"- [{p}]({p}/{INDEX})\n" for p in found]) if found else ""


def _has_files(out: Path, name: str) -> bool:
    return (out / f"{name}.md").is_file() or (out / f"{name}.tex").is_file()


def build_report(uri: str, out: str | Path, table_dir: str | Path = TABLE_DIR, layouts=LAYOUTS,
                 claims=CLAIMS, profile: str = DEFAULT_PROFILE, runs_dir: str | Path | None = None) -> list[Path]:
    """Write the report of `profile` into profile_dir(out, profile) from the exports under
    `runs_dir` (default: <out>/runs) and the database at `uri`; returns the files written."""
    check_folder(Path(out), "out")
    runs_dir = Path(out) / "runs" if runs_dir is None else Path(runs_dir)
    out, paper, reports, written, figures, kept = profile_dir(out, profile), load_paper(), {}, [], set(), {}
    old_index = (out / INDEX).read_text() if (out / INDEX).is_file() else ""
    for layout in layouts:
        runs, db_ids = table_runs(uri, runs_dir, layout.name, profile)
        conf = load_table_conf(layout.name, table_dir)
        if runs.empty and _has_files(out, layout.name):  # never replace a table by "no runs yet"
            reports[layout.name] = table_report(layout, paper, conf, runs)
            kept[layout.name] = kept_lines(old_index, reports[layout.name])
            continue
        figure, drawn = table_figure(layout, uri, runs, db_ids, out) if not runs.empty else (None, False)
        written += [figure] if drawn else []
        figures |= {figure.name} if figure else set()
        report = reports[layout.name] = table_report(layout, paper, conf, runs, figure and figure.name)
        if layout.name == "closed_loop":  # Table 5's recorded episodes, linked
            report.markdown += "\n" + closed_loop_records(uri, runs, db_ids, out)
        written.append(write_text(out / f"{layout.name}.md", report.markdown))
        written.append(write_text(out / f"{layout.name}.tex", report.latex))
    if len(kept) == len(layouts) and old_index:
        return written  # nothing regenerated: the index stays as it was
    verdicts = evaluate_claims(reports, [c for c in claims if c.table not in kept])
    text = index_text(_source(uri, runs_dir, profile), reports, verdicts, figures, kept)
    text += other_profiles(out) if profile == DEFAULT_PROFILE else ""
    written.append(write_text(out / INDEX, text))
    return written
