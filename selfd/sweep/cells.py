"""Tables -> cells: one composed config per (table, row, seed), its stage chain and its key.

A cell's config is conf/config.yaml with, in this order (a later one wins on the same key):
`+table=<name>`, the table's `overrides`, the row's overrides, the command line's, `seed=<n>`.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import TYPE_CHECKING

from selfd.errors import SelfdError
from selfd.sweep.kinds import build_cell
from selfd.sweep.config import CONF_DIR, Composer, ConfigError, merge_overrides, override_key, table_names
from selfd.sweep.options import check_options

if TYPE_CHECKING:
    from selfd.sweep.build import CellPlan

# Config keys that say how or what to run, not what a cell is: not in its key or its params.
RUNTIME_KEYS = ("executor", "runtime", "cache_dir", "tracking_uri", "rows", "seeds", "table")
# Overrides that keep a cell its table's row: the report's groups (profile, data and its roots)
# and which cells run. Any other override that changes a cell's key makes the cell a variant.
REFERENCE_KEYS = ("profile", "data", "seed", *RUNTIME_KEYS)


@dataclass
class Cell:
    table: str
    row: str
    seed: int
    config: dict  # the resolved cell config
    plan: CellPlan
    reference: bool = True  # the table's own row (False: a command-line override changed it)

    @property
    def identity(self) -> dict:
        return {k: v for k, v in self.config.items() if k not in RUNTIME_KEYS}

    @property
    def key(self) -> str:
        """Hash of the table, row, seed, cell config and stage keys: equal iff the same result."""
        spec = {"table": self.table, "row": self.row, "seed": self.seed, "config": self.identity,
                "stages": {role: n.ref for role, n in sorted(self.plan.nodes.items())}}
        return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:20]

    @property
    def run_name(self) -> str:
        return f"{self.row}/seed{self.seed}"


def user_overrides(overrides: list[str]) -> list[str]:
    """The command line's overrides less the table choice (each cell picks its own table)."""
    return [o for o in overrides if override_key(o) != "table"]


def selected_tables(cfg: dict) -> list[str]:
    if "table" not in cfg:
        raise ConfigError(f"no table given: add +table=<name>; known: {', '.join(table_names() + ['all'])}")
    name = cfg["table"]["name"]
    return table_names() if name == "all" else [name]


def table_config(name: str, overrides: list[str], compose: Composer) -> dict:
    return compose(merge_overrides([f"+table={name}"], user_overrides(overrides)))["table"]


def _rows(tables: dict[str, dict], wanted: list[str] | None) -> dict[str, list[str]]:
    """table -> the row names to run (all, or those in `wanted`, each of which must exist)."""
    known = sorted({r for t in tables.values() for r in t["rows"]})
    unknown = [r for r in (wanted or []) if r not in known]
    if unknown:
        raise ConfigError(f"unknown row {unknown[0]!r}; known: {', '.join(known)}")
    return {name: [r for r in t["rows"] if wanted is None or r in wanted] for name, t in tables.items()}


def make_cell(table: dict, row: str, seed: int, overrides: list[str], compose: Composer) -> Cell:
    try:
        cfg = compose(merge_overrides([f"+table={table['name']}"], table.get("overrides", []),
                                      table["rows"][row], user_overrides(overrides), [f"seed={seed}"]))
        check_options(cfg)  # a table's or row's own overrides may set a bad value too
        return Cell(table["name"], row, seed, cfg, build_cell(cfg, row))
    except SelfdError as e:
        raise ConfigError(f"{CONF_DIR / 'table' / (table['name'] + '.yaml')}: row {row}: {e}") from None


def expand(overrides: list[str], compose: Composer | None = None) -> list[Cell]:
    """Every cell of the table(s) chosen by `overrides` (which hold +table=<name or all>).
    Pass a Composer to share its compositions with later calls of it."""
    compose = compose or Composer()
    top = compose(overrides)
    check_options(top)  # the command line's values, named as given (before any row's prefix)
    tables = {name: top["table"] if name == top["table"]["name"] else table_config(name, overrides, compose)
              for name in selected_tables(top)}
    cells = []
    for name, rows in _rows(tables, top.get("rows")).items():
        seeds = range(top["seed"], top["seed"] + (top["seeds"] if tables[name].get("seeded", True) else 1))
        for row in rows:
            for seed in seeds:
                cells.append(make_cell(tables[name], row, seed, overrides, compose))
    if not cells:
        raise ConfigError(f"rows={top.get('rows')} selects no cell of {', '.join(tables)}")
    return mark_variants(cells, overrides, compose)


def mark_variants(cells: list[Cell], overrides: list[str], compose: Composer) -> list[Cell]:
    """cells with `reference` False where the command line's overrides changed a cell's key
    from that of its table's row (composed with only the REFERENCE_KEYS overrides)."""
    plain = [o for o in overrides if override_key(o).split(".")[0] in REFERENCE_KEYS]
    if len(plain) == len(overrides):
        return cells
    keys = {(c.table, c.row, c.seed): c.key for c in expand(plain, compose)}
    for c in cells:
        c.reference = keys.get((c.table, c.row, c.seed)) == c.key
    return cells
