"""Fig. 7's per-decade fit (selfd/report/slopes.py) and its claim over the paper's hours range."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from test_claims import _data, _runs, _scene_effect

from selfd.report.claims import FAILS, HOLDS, NOT_RUN, PAPER_HOURS, more_hours_help
from selfd.errors import SelfdError
from selfd.report.curves import hours_figure, paper_hours
from selfd.report.layouts import BY_NAME
from selfd.report.paired import pooled_data
from selfd.report.slopes import decade_slope, seed_slopes, series_slopes_section, slopes_section

HOURS = (1.0, 3.0, 10.0, 30.0, 100.0)


def _hours_data(slope: float, seeds=(0, 1, 2, 3), flat_below: float = 0.0, world: int = 0):
    """Runs of every hours value whose ADE falls by `slope` per decade (flat below `flat_below`
    hours), each seed offset by its own noise, on the same scenes."""
    rng, scenes = np.random.default_rng(world), _scene_effect(world)
    cells = {}
    for seed in seeds:
        offset = 0.02 * rng.standard_normal()
        for h in HOURS:
            drop = slope * math.log10(max(h, flat_below) if flat_below else h)
            cells[(str(h), seed)] = {"waymo": scenes + offset + drop + 0.002 * rng.standard_normal(len(scenes))}
    runs = _runs(cells)
    runs["tags.hours"] = runs["tags.row"]
    return _data(runs, BY_NAME["hours"])


def test_the_slope_per_decade_is_recovered_with_an_interval():
    data = _hours_data(-0.05)
    slopes = seed_slopes(data.long, "waymo")
    assert len(slopes) == 4 and all(s == pytest.approx(-0.05, abs=0.005) for s in slopes)
    (slope, lo, hi), n, unit = decade_slope(data, "waymo")
    assert (n, unit) == (4, "seeds") and lo < slope < hi and lo < -0.05 < hi and hi < 0
    assert decade_slope(data, "argoverse") is None  # a target without runs


def test_the_paper_range_reads_only_its_hours():
    data = _hours_data(-0.06, flat_below=10.0)  # no gain below 10 h, then -0.06 per decade
    (whole, _, _), _, _ = decade_slope(data, "waymo")
    (paper, _, _), _, _ = decade_slope(data, "waymo", low=10.0, high=100.0)
    assert paper == pytest.approx(-0.06, abs=0.005) and -0.06 < whole < -0.02
    text = slopes_section("smoke, synthetic", data, (10.0, 100.0))
    assert "### Log-linear fit (smoke, synthetic)" in text and "the paper's range (10-100 h)" in text
    row = next(line for line in text.splitlines() if line.startswith("| Waymo"))
    assert "-0.060 [" in row and "4 seeds" in row


def test_pooled_slopes_are_over_worlds():
    pooled = pooled_data([_hours_data(-0.05, world=w) for w in range(3)])
    (slope, lo, hi), n, unit = decade_slope(pooled, "waymo")
    assert (n, unit) == (3, "worlds") and lo < -0.05 < hi


def test_no_fit_for_rows_that_are_not_hours():
    data = _data(_runs({("bev_planner", 0): {"waymo": _scene_effect()}}))
    assert slopes_section("g", data, (10.0, 100.0)) == ""


def test_the_hours_claim_reads_the_papers_range():
    assert PAPER_HOURS == paper_hours()
    falls_above_10 = _hours_data(-0.06, flat_below=10.0)
    assert more_hours_help(low=10.0)(falls_above_10).status == HOLDS
    rises_above_10 = _hours_data(+0.06, flat_below=10.0)
    assert more_hours_help(low=10.0)(rises_above_10).status == FAILS
    below = _data(pd.concat([_runs({(str(h), s): {"waymo": _scene_effect()} for h in ("1.0", "3.0") for s in (0, 1)})])
                  .assign(**{"tags.hours": lambda d: d["tags.row"]}), BY_NAME["hours"])
    assert more_hours_help(low=10.0)(below).status == NOT_RUN
    assert more_hours_help()(below).status != NOT_RUN


def test_a_seed_short_of_an_hours_value_is_not_fitted():
    data = _hours_data(-0.05, seeds=(0, 1, 2))
    short = data.long[~((data.long["seed"].astype(int) == 2) & (data.long["row"] == 100.0))]
    assert len(seed_slopes(short, "waymo")) == 2 and len(seed_slopes(short, "waymo", high=30.0)) == 3


def _capacity_runs(slopes: dict[str, float], seeds=(0, 1, 2)) -> pd.DataFrame:
    """Named rows <width>_<hours> tagged with their hours and backbone, ADE falling by
    slopes[backbone] per decade."""
    rng, scenes, cells, tags = np.random.default_rng(3), _scene_effect(), {}, {}
    for backbone, slope in slopes.items():
        for h in HOURS[:3]:
            for seed in seeds:
                row = f"{backbone}_{h:g}"
                cells[(row, seed)] = {"waymo": scenes + slope * math.log10(h) + 0.002 * rng.standard_normal(len(scenes))}
                tags[row] = (str(h), backbone)
    runs = _runs(cells)
    return runs.assign(**{"tags.hours": runs["tags.row"].map(lambda r: tags[r][0]),
                          "tags.backbone": runs["tags.row"].map(lambda r: tags[r][1])})


def test_the_capacity_fit_is_per_backbone():
    runs = _capacity_runs({"resnet18_w16": -0.02, "resnet18_w32": -0.08})
    text = series_slopes_section(runs, "backbone")
    assert "### Log-linear fit per backbone (smoke, synthetic world 0)" in text and "over 1-10 h" in text
    head = next(line for line in text.splitlines() if line.startswith("| target"))
    assert [c.strip() for c in head.split("|")[2:4]] == ["resnet18_w16", "resnet18_w32"]
    row = next(line for line in text.splitlines() if line.startswith("| Waymo")).split("|")
    assert row[2].strip().startswith("-0.020 [") and row[3].strip().startswith("-0.080 [") and "3 seeds" in row[3]
    assert series_slopes_section(runs.drop(columns="tags.backbone"), "backbone") == ""


def test_the_capacity_curve_draws_a_line_per_backbone_and_target(tmp_path):
    runs = _capacity_runs({"resnet18_w16": -0.02, "resnet18_w32": -0.08})
    fig = hours_figure(runs, metrics=("ade",), series="backbone")
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert fig.legends[0].get_title().get_text() == "smoke, synthetic world 0"
    bare = hours_figure(runs, metrics=("ade",), paper=(), series="backbone")  # a table not the paper's
    assert not [p for p in bare.axes[0].patches if "paper's range" in p.get_label()] and bare.axes[0].get_xlim()[1] < 20
    assert sorted(label for label in labels if label.startswith("Waymo")) == [
        "Waymo (resnet18_w16)", "Waymo (resnet18_w32)"]
    variant = runs.assign(report_row=runs["tags.row"].where(runs["tags.backbone"] == "resnet18_w16", "other (x=1)"))
    fig = hours_figure(variant, metrics=("ade",), series="backbone")  # the variants' runs left out: one backbone
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert [label for label in labels if label.startswith("Waymo")] == ["Waymo"]
    assert fig.legends[0].get_title().get_text() == "smoke, synthetic world 0, resnet18_w16"
    with pytest.raises(SelfdError, match="no runs with a backbone tag"):
        hours_figure(runs.drop(columns="tags.backbone"), series="backbone")
