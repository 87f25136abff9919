"""The kinds of cell a table's `cell` can name. Adding one is a builder (cfg, row) -> CellPlan
registered here."""
from __future__ import annotations

from collections.abc import Callable

from selfd.errors import SelfdError
from selfd.sweep.build import CellPlan, statistics, supervised
from selfd.sweep.closed_loop_cells import closed_loop
from selfd.sweep.recipes import blind, fixmatch, selfd

CELL_KINDS: dict[str, Callable[[dict, str], CellPlan]] = {
    "supervised": supervised, "statistics": statistics, "selfd": selfd, "fixmatch": fixmatch,
    "closed_loop": closed_loop, "blind": blind}


def build_cell(cfg: dict, name: str) -> CellPlan:
    kind = cfg["table"].get("cell")
    if kind not in CELL_KINDS:
        raise SelfdError(f"table {cfg['table']['name']!r}: unknown cell kind {kind!r}; "
                         f"known: {', '.join(CELL_KINDS)}")
    return CELL_KINDS[kind](cfg, name)
