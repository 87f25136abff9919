"""What a table shows, from its own config conf/table/<name>.yaml (read as plain YAML).

The keys used: `rows` (their order), `columns` ([{target, subset, metrics (optional: this
column's, else the table's)}]) and `metrics`; target
`source` means the row's own dataset (Table 7, whose rows are datasets).
"""
from __future__ import annotations

from pathlib import Path

import yaml

from selfd.errors import SelfdError
from selfd.report.layouts import Layout

TABLE_DIR = Path(__file__).resolve().parents[2] / "conf" / "table"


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


def declared_columns(conf: dict, layout: Layout, path: str = "") -> list[tuple[str, str, str]]:
    """(target, subset, metric) for each declared column x metric, in the config's order."""
    columns = []
    for entry in conf.get("columns") or []:
        if not isinstance(entry, dict) or "target" not in entry:
            raise SelfdError(f"{path or layout.name}: column {entry!r}: expected {{target, subset}}")
        target = "" if layout.row_field == "target" and entry["target"] == "source" else entry["target"]
        metrics = entry.get("metrics") or conf.get("metrics") or []  # a column's own metrics win
        columns += [(target, entry.get("subset", "all"), m) for m in metrics]
    return columns
