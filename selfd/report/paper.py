"""The paper's numbers (selfd/report/paper_tables.yaml, the project's own copy) as long tables."""
from __future__ import annotations

from pathlib import Path

import pandas as pd
import yaml

from selfd.errors import SelfdError
from selfd.report.layouts import split_column
from selfd.report.table_conf import TableSpec

PAPER_FILE = Path(__file__).with_name("paper_tables.yaml")
CELL_COLUMNS = ["row", "target", "subset", "metric", "value"]


def load_paper(path: str | Path = PAPER_FILE) -> dict:
    try:
        return yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise SelfdError(f"{path}: cannot read the paper's tables: {exc}") from None


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _row_cells(row: str, entry: dict, spec: TableSpec) -> list[tuple]:
    """One paper row -> (row, target, subset, metric, value) tuples."""
    cells = []
    for key, value in entry.items():
        if isinstance(value, dict):  # per-column numbers: {target[_subset]: {metric: value}}
            target, subset = split_column(key)
            cells += [(row, target, subset, m, float(v)) for m, v in value.items() if _is_number(v)]
        elif _is_number(value):      # numbers of the row itself (rows that are datasets: no target)
            target = "" if spec.row_field == "target" else spec.target
            cells.append((row, target, "all", key, float(value)))
    return cells


def _rows(table: dict) -> dict[str, dict]:
    """The rows of a paper table; Table 4/8's per-source rows become `<source>/<row>`."""
    if "sources" in table:
        return {f"{source}/{row}": entry for source, rows in table["sources"].items()
                for row, entry in rows.items()}
    return table.get("rows") or {}


def paper_cells(spec: TableSpec, paper: dict) -> pd.DataFrame:
    """The paper's numbers of one table as rows (row, target, subset, metric, value)."""
    table = paper.get(spec.paper_key) or {}
    cells = [c for row, entry in _rows(table).items() for c in _row_cells(row, entry, spec)]
    return pd.DataFrame(cells, columns=CELL_COLUMNS)


def paper_rows(spec: TableSpec, paper: dict) -> list[str]:
    """The paper's row order."""
    return list(_rows(paper.get(spec.paper_key) or {}))


def paper_flags(spec: TableSpec, paper: dict) -> pd.DataFrame:
    """Boolean row descriptors (Table 1's Command / Speed) as yes/no columns, by row."""
    rows = _rows(paper.get(spec.paper_key) or {})
    flags = {row: {k.capitalize(): "yes" if v else "no" for k, v in entry.items() if isinstance(v, bool)}
             for row, entry in rows.items()}
    return pd.DataFrame.from_dict(flags, orient="index") if any(flags.values()) else pd.DataFrame()


def paper_title(spec: TableSpec, paper: dict) -> str:
    """The paper's title of the table, else the table's own, else its name."""
    table = paper.get(spec.paper_key) or {}
    return table.get("title") or spec.title or spec.name.replace("_", " ").capitalize()


def paper_note(spec: TableSpec, paper: dict) -> str:
    return (paper.get(spec.paper_key) or {}).get("note", "")
