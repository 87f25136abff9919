"""The sweep's fast compose path (selfd/sweep/config.py, Composer: one Hydra composition per set
of group choices, then the value overrides applied to a copy) gives what Hydra's own compose
gives, for every row and seed of every table at profile=smoke."""
from __future__ import annotations

from hydra import compose
from omegaconf import OmegaConf

from selfd.sweep.cells import expand
from selfd.sweep.config import CONFIG, Composer, group_choices, hydra_session, table_names


class _Recording(Composer):
    """A Composer that keeps every override list it was asked for and what it gave back."""

    def __init__(self):
        super().__init__()
        self.calls: list[tuple[list[str], dict]] = []

    def __call__(self, overrides: list[str]) -> dict:
        cfg = super().__call__(overrides)
        self.calls.append((list(overrides), cfg))
        return cfg


def _differences(got: dict, want: dict, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ (or exist on one side only)."""
    if not (isinstance(got, dict) and isinstance(want, dict)):
        return [] if got == want else [prefix.rstrip(".") or "<root>"]
    out = []
    for key in sorted(got.keys() | want.keys(), key=str):
        if key not in got or key not in want:
            out.append(f"{prefix}{key}")
        else:
            out += _differences(got[key], want[key], f"{prefix}{key}.")
    return out


def test_fast_compose_equals_hydra_compose_for_every_row_of_every_table():
    fast = _Recording()
    cells = expand(["+table=all", "profile=smoke"], fast)
    assert {c.table for c in cells} == set(table_names())
    rows = [overrides for overrides, _ in fast.calls if any(o.startswith("seed=") for o in overrides)]
    assert len(rows) == len(cells)  # every cell's composition is among those checked
    assert len({group_choices(o) for o, _ in fast.calls}) < len(rows)  # most rows share a base: the fast path
    with hydra_session():
        for overrides, got in fast.calls:
            want = OmegaConf.to_container(compose(CONFIG, overrides=overrides), resolve=True)
            assert got == want, f"{overrides}: fast path differs at {_differences(got, want)[:5]}"
