"""What a table is, for the report: one TableSpec per conf/table/<name>.yaml (read as plain
YAML; only selfd.sweep knows Hydra). A new table is one YAML file (and, optionally, its claims:
selfd/report/claims.py); nothing in the report branches on a table's name.

A file is a table when it has `rows` (`all.yaml`, which names every table, has none). The keys
the report reads:

- `rows`: their order (the report's rows; the paper's rows, then ours, follow);
- `columns`: [{target, subset, metrics (optional: this column's, else the table's)}] and
  `metrics`; target `source` means the row's own dataset (Table 7, whose rows are datasets);
- `title`: the title where the paper has no table to take one from (Fig. 7);
- `report`: what the report makes of the table, all optional (REPORT_KEYS):
  - `label`: the paper's numbering ("Table 1"; default: the table's name);
  - `order`: its place among the tables (index.md; default: after the numbered ones);
  - `paper`: its key in selfd/report/paper_tables.yaml, the paper's numbers and title;
  - `target`: the target of paper rows that give numbers without one (Table 1's nS-Singapore);
  - `row_field`: which run field makes the rows: `row` (the row tag), `target` (the dataset:
    Table 7) or `hours` (the hours tag, as numbers: Fig. 7);
  - `counts`: the numbers are counts (every logged metric, no "best");
  - `figure`: {kind, file, link, row, series}: `hours_curve` (drawn from the runs,
    selfd/report/curves.py; `series`: a run tag whose values are lines of their own),
    `bars` (the table's columns as grouped bars per row, selfd/report/bars.py) or `artifact` (the
    file the latest run of `row` logged); embedded in the table's page and linked from index.md as `link`;
  - `episodes`: link the closed-loop episodes the runs recorded (selfd/report/episodes.py);
  - `setting_skip`: params the setting note leaves out (default: the closed-loop knobs);
  - `note`: a note of the table's own shown above it (what an unusual column means).

The sweep composes the same file as the `table` group (the `report` block rides along under
`table`, which is never part of a cell's key, params or stage configs).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from functools import lru_cache
from pathlib import Path

import yaml

from selfd.errors import SelfdError

TABLE_DIR = Path(__file__).resolve().parents[2] / "conf" / "table"
ROW_FIELDS = ("row", "target", "hours")
FIGURE_KINDS = ("hours_curve", "artifact", "bars")
CLOSED_LOOP_KNOBS = ("profile.closed_loop",)  # the profile's closed-loop scale: Table 5's only


@dataclass(frozen=True)
class Figure:
    kind: str                 # hours_curve | artifact | bars (FIGURE_KINDS)
    file: str                 # its name next to the table's report, e.g. hours.png
    link: str = "figure"      # its link text in index.md
    row: str = ""             # artifact: the row whose latest run logged `file`
    series: str = ""          # hours_curve: the run tag whose values are separate lines (capacity: backbone)


@dataclass(frozen=True)
class TableSpec:
    """One table of the report: everything build, render, latex and curves need to know."""
    name: str                 # conf/table/<name>.yaml; MLflow experiment selfd/<name>
    label: str = ""           # the paper's numbering
    order: float = math.inf   # place in the report
    paper_key: str = ""       # key in paper_tables.yaml ("": the paper has no such table)
    target: str = ""          # the target of paper rows that give numbers without one
    row_field: str = "row"    # which run field makes the rows: row | target | hours
    counts: bool = False      # numbers are counts: all logged metrics, no "best"
    title: str = ""           # the table's own title (where the paper has no table to take one from)
    rows: tuple[str, ...] = ()                       # declared row order
    columns: tuple[tuple[str, str, str], ...] = ()   # declared (target, subset, metric)
    figure: Figure | None = None
    episodes: bool = False    # closed-loop recorded episodes linked below the table
    setting_skip: tuple[str, ...] = CLOSED_LOOP_KNOBS
    note: str = ""            # the table's own note, shown with the setting notes
    report_keys: tuple[str, ...] | None = field(default=None, compare=False)  # those the file gives (None: no block)
    path: str = field(default="", compare=False)

    def with_conf(self, conf: dict, where: str = "") -> "TableSpec":
        """This table with the rows and columns of a config of it (its file's, or a test's)."""
        columns = _columns(conf, self.row_field, where or self.path or self.name)
        return replace(self, rows=tuple(declared_rows(conf)), columns=tuple(columns))


# report: key -> TableSpec field
REPORT_KEYS = {"label": "label", "order": "order", "paper": "paper_key", "target": "target",
               "row_field": "row_field", "counts": "counts", "figure": "figure", "episodes": "episodes",
               "setting_skip": "setting_skip", "note": "note"}


def load_table_conf(name: str, table_dir: str | Path = TABLE_DIR) -> dict:
    """The table's config, {} when the table has none yet."""
    path = Path(table_dir) / f"{name}.yaml"
    if not path.is_file():
        return {}
    try:
        conf = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise SelfdError(f"{path}: not valid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(conf, dict):
        raise SelfdError(f"{path}: expected a mapping of table settings")
    return conf


def declared_rows(conf: dict) -> list[str]:
    return list(conf.get("rows") or {})


def _columns(conf: dict, row_field: str, where: str) -> list[tuple[str, str, str]]:
    columns = []
    for entry in conf.get("columns") or []:
        if not isinstance(entry, dict) or "target" not in entry:
            raise SelfdError(f"{where}: column {entry!r}: expected {{target, subset}}")
        target = "" if row_field == "target" and entry["target"] == "source" else entry["target"]
        metrics = entry.get("metrics") or conf.get("metrics") or []  # a column's own metrics win
        columns += [(target, entry.get("subset", "all"), m) for m in metrics]
    return columns


def declared_columns(conf: dict, spec: TableSpec, path: str = "") -> list[tuple[str, str, str]]:
    """(target, subset, metric) for each declared column x metric, in the config's order."""
    return _columns(conf, spec.row_field, path or spec.name)


def _figure(value, where: str) -> Figure:
    if not isinstance(value, dict):
        raise SelfdError(f"{where}: report.figure: expected {{kind, file, link, row, series}}, got {value!r}")
    known = {f.name for f in fields(Figure)}
    if unknown := sorted(set(value) - known):
        raise SelfdError(f"{where}: report.figure: unknown key {unknown[0]!r}; known: {', '.join(sorted(known))}")
    if missing := [k for k in ("kind", "file") if k not in value]:
        raise SelfdError(f"{where}: report.figure: no {missing[0]}")
    figure = Figure(**{k: str(v) for k, v in value.items()})
    if figure.kind not in FIGURE_KINDS:
        raise SelfdError(f"{where}: report.figure.kind {figure.kind!r}: expected one of {', '.join(FIGURE_KINDS)}")
    if figure.kind == "artifact" and not figure.row:
        raise SelfdError(f"{where}: report.figure: an artifact names the row whose run logged it")
    return figure


def _report_fields(report, where: str) -> dict:
    """The TableSpec fields of a `report` block, checked."""
    if not isinstance(report, dict):
        raise SelfdError(f"{where}: report: expected a mapping, got {report!r}")
    if unknown := sorted(set(report) - set(REPORT_KEYS)):
        raise SelfdError(f"{where}: report: unknown key {unknown[0]!r}; known: {', '.join(REPORT_KEYS)}")
    out = {REPORT_KEYS[k]: v for k, v in report.items() if v is not None}
    for key in ("label", "paper_key", "target", "note"):
        if key in out:
            out[key] = str(out[key])
    if "order" in out and (isinstance(out["order"], bool) or not isinstance(out["order"], (int, float))):
        raise SelfdError(f"{where}: report.order: expected a number, got {out['order']!r}")
    if out.get("row_field", "row") not in ROW_FIELDS:
        raise SelfdError(f"{where}: report.row_field {out['row_field']!r}: expected one of {', '.join(ROW_FIELDS)}")
    for key in ("counts", "episodes"):
        if not isinstance(out.get(key, False), bool):
            raise SelfdError(f"{where}: report.{key}: expected true or false, got {out[key]!r}")
    if "setting_skip" in out:
        if not isinstance(out["setting_skip"], list):
            raise SelfdError(f"{where}: report.setting_skip: expected a list of param prefixes")
        out["setting_skip"] = tuple(map(str, out["setting_skip"]))
    if "figure" in out:
        out["figure"] = _figure(out["figure"], where)
    return out


def table_spec(conf: dict, name: str, where: str = "") -> TableSpec:
    """The spec of table `name` from its config (the parsed conf/table/<name>.yaml)."""
    where = where or name
    if conf.get("name", name) != name:
        raise SelfdError(f"{where}: name {conf['name']!r} is not the file's name {name!r}")
    report = conf.get("report")
    given = _report_fields(report, where) if report is not None else {}
    spec = TableSpec(name, **({"label": name} | given), title=str(conf.get("title") or ""), path=where,
                     report_keys=None if report is None else tuple(report))
    return spec.with_conf(conf, where)


def load_spec(name: str, table_dir: str | Path = TABLE_DIR) -> TableSpec:
    path = Path(table_dir) / f"{name}.yaml"
    if not path.is_file():
        raise SelfdError(f"{path}: no such table")
    return table_spec(load_table_conf(name, table_dir), name, str(path))


def load_specs(table_dir: str | Path = TABLE_DIR) -> list[TableSpec]:
    """Every table in `table_dir` (files with rows), in report order (`order`, then name)."""
    folder = Path(table_dir)
    if not folder.is_dir():
        raise SelfdError(f"table_dir={folder}: no such folder")
    specs = [table_spec(conf, p.stem, str(p)) for p in sorted(folder.glob("*.yaml"))
             if "rows" in (conf := load_table_conf(p.stem, folder))]
    return sorted(specs, key=lambda s: (s.order, s.name))


@lru_cache(maxsize=None)
def _project_specs() -> tuple[TableSpec, ...]:
    return tuple(load_specs(TABLE_DIR))


def project_specs() -> list[TableSpec]:
    """The project's tables (conf/table), read once per process."""
    return list(_project_specs())


def spec_problems(spec: TableSpec, paper: dict) -> list[str]:
    """What a committed table's spec lacks: a report block, a label and order, a paper key
    that the paper's tables have, declared columns, a figure the report can make."""
    where = spec.path or spec.name
    if spec.report_keys is None:
        problems = [f"{where}: no report block"]
    else:
        problems = [f"{where}: report.{k} missing" for k in ("label", "order") if k not in spec.report_keys]
    if spec.paper_key and spec.paper_key not in paper:
        problems.append(f"{where}: report.paper {spec.paper_key!r} is not a table of paper_tables.yaml")
    if not spec.columns:
        problems.append(f"{where}: no columns x metrics")
    if (spec.figure and spec.figure.kind == "hours_curve" and spec.paper_key
            and "hours" not in (paper.get(spec.paper_key) or {})):
        problems.append(f"{where}: an hours curve of a paper table needs its hours range (paper_tables.yaml)")
    if spec.figure and spec.figure.kind == "artifact" and spec.figure.row not in spec.rows:
        problems.append(f"{where}: report.figure.row {spec.figure.row!r} is not a row of the table")
    return problems
