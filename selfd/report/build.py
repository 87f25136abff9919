"""`make report`: every table of one profile from its runs -> <table>.md, .tex, figures and
index.md with the claims. The runs are the committed exports (reports/runs/<profile>/<table>/)
and the MLflow database when there is one, merged by run_id (never the cache).

The tables are the specs of conf/table/*.yaml (selfd/report/table_conf.py), in their order; a
table's figure and its linked closed-loop episodes are what its spec says, its claims those
registered for it (selfd/report/claims.py).

Reports are never lost: the default profile writes reports/, another profile reports/<profile>/
(only when asked); a table with no runs of the profile keeps its files, and its figure and index
lines, as they were.
"""
from __future__ import annotations

from itertools import groupby
from pathlib import Path

import pandas as pd


from selfd.core.io import atomic_write
from selfd.report.aggregate import resolve_variants
from selfd.report.claims import (NOT_RUN, Claim, Verdict, judge, registered_claims, resolution, source_groups,
                                 table_groups)
from selfd.report.bars import plot_bars
from selfd.report.ceilings import ceilings_section, headroom_line
from selfd.report.failures import failures_section
from selfd.report.claims_table import claims_rows, paper_data, plot_claims
from selfd.report.curves import paper_hours, plot_hours_curve
from selfd.report.episodes import closed_loop_records
from selfd.report.paper import load_paper
from selfd.report.power import power_section, world_power_section
from selfd.report.slopes import series_slopes_section, slopes_section
from selfd.report.strata import strata_section
from selfd.report.table_conf import TABLE_DIR, TableSpec, load_specs
from selfd.report.tables import TableReport, table_report
from selfd.errors import SelfdError
from selfd.tracking import fetch_artifact
from selfd.tracking.export import check_folder, read_exports
from selfd.tracking.reader import records_frame, run_records

DEFAULT_PROFILE = "laptop"  # conf/config.yaml's default profile: its reports are reports/<table>.*
INDEX, CLAIMS_FIGURE = "index.md", "claims.png"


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


def artifact_figure(uri: str, runs: pd.DataFrame, row: str, name: str, out: Path) -> Path | None:
    """out/<name> from the latest run of `row` that logged an artefact `name` (e.g. the what-if
    figure, Fig. 3, that the label stage's cells log: selfd/stages/label.py)."""
    if runs.empty or "tags.row" not in runs:
        return None
    picked = runs[runs["tags.row"] == row].sort_values("start_time", ascending=False)
    for run_id in picked["run_id"]:
        if (path := fetch_artifact(uri, run_id, name, out / name)) is not None:
            return path
    return None


def _replace_figure(path: Path, make) -> tuple[Path | None, bool]:
    """`make()` draws the figure (None: the runs have none); a stale one is removed."""
    if (drawn := make()) is None:
        path.unlink(missing_ok=True)
    return drawn, drawn is not None


def table_figure(spec: TableSpec, uri: str, runs: pd.DataFrame, db_ids: set[str], out: Path,
                 paper: dict | None = None) -> tuple[Path | None, bool]:
    """The figure of a regenerated table (its spec's: an hours curve, a run's artefact) or None,
    and whether it was written now. An artefact lives in MLflow only: with none of the runs of
    its row in the database (other rows' runs, e.g. a control rerun alone, do not count), the
    one there is kept."""
    figure = spec.figure
    if figure is None:
        return None, False
    path = out / figure.file
    if figure.kind == "hours_curve":
        hours = paper_hours(spec, paper) if spec.paper_key else ()  # a table not the paper's shades no range

        def curve():
            try:
                return plot_hours_curve(resolve_variants(runs, spec)[0], path, paper=hours, series=figure.series)
            except SelfdError:  # no run with an hours tag
                return None
        return _replace_figure(path, curve)
    if figure.kind == "bars":
        return _replace_figure(path, lambda: plot_bars(runs, spec, path))
    in_db = runs[runs["run_id"].isin(db_ids)]
    if "tags.row" in in_db:  # the database must hold runs of the figure's row to replace it
        in_db = in_db[in_db["tags.row"] == figure.row]
    if in_db.empty:
        return (path if path.is_file() else None), False
    return _replace_figure(path, lambda: artifact_figure(uri, in_db, figure.row, figure.file, out))


def evaluate_claims(reports: dict[str, TableReport], claims=None) -> list[tuple[Claim, str, Verdict]]:
    """(claim, "profile, data" or "", verdict) for each claim (default: every registered one) and
    each group its table has, table by table in the order of `claims`; a table's image gate gates
    its other claims (claims.judge)."""
    claims = registered_claims() if claims is None else claims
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


def paper_claims(reports: dict[str, TableReport], paper: dict, claims: list[Claim]) -> dict[Claim, Verdict]:
    """Each claim's verdict on the paper's own numbers (exact points, never gated), where printed."""
    out = {}
    for table in dict.fromkeys(c.table for c in claims):
        report = reports.get(table)
        if report is None or (data := paper_data(report.spec, paper)) is None:
            continue
        mine = list(dict.fromkeys(c for c in claims if c.table == table))
        out |= {c: v for c, v in zip(mine, judge(mine, data)) if v.status != NOT_RUN}
    return out


def kept_lines(old_index: str, report: TableReport) -> list[str]:
    """A kept table's lines of the earlier index.md: its table line, then its claim lines."""
    label, name = report.spec.label, report.spec.name
    lines = old_index.splitlines()
    table = [line for line in lines if line.startswith(f"- [{label}: ")]
    claims = [line for line in lines if line.startswith(f"- {label}: ")]
    return (table or [f"- [{label}: {report.title}]({name}.md) ([LaTeX]({name}.tex)): kept"]) + claims


def index_text(source: str, reports: dict[str, TableReport], verdicts, figures: set[str],
               kept: dict[str, list[str]] | None = None, paper_verdicts: dict | None = None) -> str:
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
        figure = r.spec.figure
        extra = f", [{figure.link}]({figure.file})" if figure and figure.file in figures else ""
        lines.append(f"- [{r.spec.label}: {r.title}]({name}.md) ([LaTeX]({name}.tex){extra}): {state}")
    if kept:
        lines += ["", "Kept from an earlier build (this one has no runs of their profile): "
                  + ", ".join(reports[n].spec.label for n in kept) + "."]
    labels = {name: r.spec.label for name, r in reports.items()}
    headroom = {(name, group): text for name, r in reports.items() if name not in kept and r.stats
                for group, data in table_groups(r) if (text := headroom_line(name, data))}
    grid, _ = claims_rows(verdicts, paper_verdicts or {}, labels, headroom)
    lines += ["", "## Claims", "", "Whether each of the paper's claims holds on these runs, per group (profile, "
              "data and the world draw) and pooled over world draws: the verdict and its effect, the claim's row's "
              "relative gain over the row it is compared with (positive: better) with its 95 % interval (a bootstrap "
              "over eval scenes matched by seed and scene; pooled: over worlds, then seeds, then scenes). It holds or "
              "does not hold when the interval lies on one side, else it is unresolved. Where a claim reads several "
              "targets the effect shown is the one that decides it; the evidence below gives them all.", ""]
    lines += (["![claims at a glance](claims.png)", ""] if "claims.png" in figures else [])
    lines += [grid.to_markdown(index=False, disable_numparse=True), "", "### Evidence", ""]
    for table, rows in groupby(verdicts, key=lambda v: v[0].table):
        report = reports.get(table)
        label = report.spec.label if report else table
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


def build_report(uri: str, out: str | Path, table_dir: str | Path = TABLE_DIR,
                 layouts: list[TableSpec] | None = None, claims: list[Claim] | None = None,
                 profile: str = DEFAULT_PROFILE, runs_dir: str | Path | None = None) -> list[Path]:
    """Write the report of `profile` into profile_dir(out, profile) from the exports under
    `runs_dir` (default: <out>/runs) and the database at `uri`; returns the files written.
    The tables: `layouts` (TableSpecs), default every table of `table_dir`; the claims: default
    every registered one."""
    check_folder(Path(out), "out")
    specs = load_specs(table_dir) if layouts is None else list(layouts)
    if not specs:
        raise SelfdError(f"table_dir={table_dir}: no table to report (a <name>.yaml with rows)")
    claims = registered_claims() if claims is None else claims
    runs_dir = Path(out) / "runs" if runs_dir is None else Path(runs_dir)
    out, paper, reports, written, figures, kept = profile_dir(out, profile), load_paper(), {}, [], set(), {}
    old_index = (out / INDEX).read_text() if (out / INDEX).is_file() else ""
    for spec in specs:
        runs, db_ids = table_runs(uri, runs_dir, spec.name, profile)
        if runs.empty and _has_files(out, spec.name):  # never replace a table by "no runs yet"
            reports[spec.name] = table_report(spec, paper, runs=runs)
            kept[spec.name] = kept_lines(old_index, reports[spec.name])
            continue
        figure, drawn = table_figure(spec, uri, runs, db_ids, out, paper) if not runs.empty else (None, False)
        written += [figure] if drawn else []
        figures |= {figure.name} if figure else set()
        report = reports[spec.name] = table_report(spec, paper, runs=runs, figure=figure and figure.name)
        report.markdown += "".join("\n" + text for whole, full in table_groups(report, pooled=False)
                                   for group, data in source_groups(spec.name, whole, full)
                                   for section in (ceilings_section, strata_section, power_section,
                                                   failures_section)
                                   if (text := section(spec.name, group, data)))
        report.markdown += "".join("\n" + text for group, data in table_groups(report)
                                   if data.worlds and (text := world_power_section(spec.name, group, data)))
        if spec.figure and spec.figure.kind == "hours_curve" and spec.figure.series:  # the capacity curve's fit
            report.markdown += series_slopes_section(resolve_variants(runs, spec)[0], spec.figure.series)
        elif spec.figure and spec.figure.kind == "hours_curve":  # Fig. 7: the per-decade fit
            hours = paper_hours(spec, paper)
            report.markdown += "".join("\n" + text for group, data in table_groups(report)
                                       if (text := slopes_section(group, data, hours)))
        if spec.episodes:  # the recorded closed-loop episodes, linked (Table 5)
            report.markdown += "\n" + closed_loop_records(uri, runs, db_ids, out, folder=spec.name)
        written.append(write_text(out / f"{spec.name}.md", report.markdown))
        written.append(write_text(out / f"{spec.name}.tex", report.latex))
    if len(kept) == len(specs) and old_index:
        return written  # nothing regenerated: the index stays as it was
    verdicts = evaluate_claims(reports, [c for c in claims if c.table not in kept])
    on_paper = paper_claims(reports, paper, [c for c, _, _ in verdicts])
    labels = {name: r.spec.label for name, r in reports.items()}
    if plot_claims(verdicts, on_paper, labels, out / CLAIMS_FIGURE) is not None:
        written.append(out / CLAIMS_FIGURE)
        figures.add(CLAIMS_FIGURE)
    text = index_text(_source(uri, runs_dir, profile), reports, verdicts, figures, kept, on_paper)
    text += other_profiles(out) if profile == DEFAULT_PROFILE else ""
    written.append(write_text(out / INDEX, text))
    return written
