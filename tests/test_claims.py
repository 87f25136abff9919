"""Claim verdicts with uncertainty: the interval statistics on known answers, the claims on
synthetic runs (per-scene, per-seed only, one seed), the image gate, and the paper's numbers."""
from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from selfd.report import intervals
from selfd.report.aggregate import runs_to_long, summarize
from selfd.report.claims import (CLAIMS, FAILS, Claim, HOLDS, NOT_RUN, UNRESOLVED, all_of, best_of, better,
                                 better_on_every_target, domain_shift, image_gate, judge, night_harder,
                                 no_clear_gain, resolution)
from selfd.report.layouts import BY_NAME
from selfd.report.paired import TableData, compare, table_data
from selfd.report.paper import load_paper, paper_cells
from selfd.sweep.cell_log import cell_scenes

LAYOUT = BY_NAME["pseudo_labeling"]
SCENES = 40


def _scene_effect(seed: int = 0) -> np.ndarray:
    """Per-scene ADE shared by every row: scenes differ far more than rows do."""
    return 1.0 + 0.3 * np.abs(np.random.default_rng(seed).standard_normal(SCENES))


def _runs(cells: dict, with_scenes: bool = True) -> pd.DataFrame:
    """cells: {(row, seed): {target: per-scene ADE (SCENES,)}} -> a run table as the report reads it;
    frames per scene vary (2..4), so frame weighting matters."""
    records = []
    for (row, seed), targets in cells.items():
        rec = {"run_id": f"{row}-{seed}", "start_time": len(records), "tags.row": row, "tags.seed": str(seed),
               "tags.profile": "smoke", "tags.data": "synthetic", "scenes": {} if with_scenes else None}
        for target, values in targets.items():
            frames = np.arange(len(values)) % 3 + 2
            rec[f"metrics.{target}/all/ade"] = float(np.average(values, weights=frames))
            if with_scenes:
                rec["scenes"][target] = {"all": {f"{target}-{i:03d}": {"ade": float(v), "n": int(n)}
                                                 for i, (v, n) in enumerate(zip(values, frames))}}
        records.append(rec)
    return pd.DataFrame(records)


def _data(runs: pd.DataFrame, layout=LAYOUT) -> TableData:
    stats = summarize(runs_to_long(runs, layout)).drop(columns=["profile", "data"])
    return table_data(layout, stats, runs)


def _pair(offset: float, seeds=(0, 1, 2), noise: float = 0.05, target: str = "waymo", **rows) -> dict:
    """Rows "new" (base + offset) and "base" on the same scenes, with per-seed noise."""
    rng, base = np.random.default_rng(1), _scene_effect()
    cells = {}
    for seed in seeds:
        cells[("base", seed)] = {target: base + noise * rng.standard_normal(SCENES)}
        cells[("new", seed)] = {target: base + offset + noise * rng.standard_normal(SCENES)}
    return cells


@pytest.mark.parametrize("offset, status", [(-0.2, HOLDS), (0.0, UNRESOLVED), (0.2, FAILS)])
def test_better_clear_identical_reversed(offset, status):
    data = _data(_runs(_pair(offset, noise=0.0 if offset == 0 else 0.05)))
    verdict = better("new", "base", target="waymo")(data)
    assert verdict.status == status and "3 seeds × 40 scenes" in verdict.evidence
    iv = compare(data, ("new", "waymo"), ("base", "waymo")).interval
    assert iv.lo <= iv.diff <= iv.hi and abs(iv.diff - offset) <= 3 * iv.se + 1e-12


def test_small_gain_on_few_scenes_is_unresolved():
    base = _scene_effect()[:4]
    cells = {("base", 0): {"waymo": base}, ("new", 0): {"waymo": base + np.array([0.1, -0.15, 0.05, -0.08])}}
    verdict = better("new", "base", target="waymo")(_data(_runs(cells)))
    assert verdict.status == UNRESOLVED and "1 paired seed, 4 scenes, too few to resample" in verdict.evidence


def test_bootstrap_standard_error_matches_theory():
    """iid per-scene differences with sd 0.2 on 40 equal-weight scenes: SE = 0.2 / sqrt(40)."""
    d = np.random.default_rng(3).standard_normal(SCENES)
    d = 0.2 * (d - d.mean()) / d.std()
    a = intervals.cell([1.0 + d], np.ones((1, SCENES)))
    b = intervals.cell([np.ones(SCENES)], np.ones((1, SCENES)))
    iv = intervals.bootstrap(a, b)
    assert iv.se == pytest.approx(0.2 / math.sqrt(SCENES), rel=0.1)
    assert iv.diff == pytest.approx(0.0, abs=1e-12) and iv.lo < 0 < iv.hi
    assert iv.hi - iv.lo == pytest.approx(2 * 1.96 * iv.se, rel=0.1)


def test_means_are_frame_weighted_and_skip_missing():
    c = intervals.cell([[1.0, 3.0, np.nan], [2.0, 2.0, 2.0]], [[1, 3, 5], [1, 1, 0]])
    assert intervals.means(c, np.ones((1, 2)), np.ones((1, 3)))[0] == pytest.approx((2.5 + 2.0) / 2)


def test_pairing_by_scene_narrows_the_interval():
    rng = np.random.default_rng(4)
    base = 1.0 + np.abs(rng.standard_normal(SCENES))   # scenes spread ~0.6 m: far more than the gain
    a = intervals.cell([base - 0.1 + 0.02 * rng.standard_normal(SCENES)], np.ones((1, SCENES)))
    b = intervals.cell([base], np.ones((1, SCENES)))
    paired, unpaired = intervals.bootstrap(a, b), intervals.bootstrap(a, b, paired=False)
    assert paired.hi < 0 < unpaired.hi and paired.se < unpaired.se / 3


def test_t_interval_over_seeds_known_answer():
    iv = intervals.over_seeds([2.0, 3.0, 4.0], [1.0, 1.0, 1.0])   # differences 1, 2, 3
    half = 4.303 * 1.0 / math.sqrt(3)
    assert (iv.diff, iv.lo, iv.hi) == pytest.approx((2.0, 2.0 - half, 2.0 + half))
    assert math.isnan(intervals.over_seeds([2.0], [1.0]).lo)
    assert intervals.t975(30) == 2.042 and intervals.t975(31) == pytest.approx(2.040, abs=2e-3)
    assert intervals.t975(10_000) == pytest.approx(1.960, abs=1e-3)


def test_without_per_scene_data_seed_level_or_no_interval():
    cells = _pair(-0.2)
    verdict = better("new", "base", target="waymo")(_data(_runs(cells, with_scenes=False)))
    assert verdict.status == HOLDS and "3 paired seeds, no per-scene data" in verdict.evidence
    one = {k: v for k, v in cells.items() if k[1] == 0}
    verdict = better("new", "base", target="waymo")(_data(_runs(one, with_scenes=False)))
    assert verdict.status == UNRESOLVED and "no interval: 1 paired seed, no per-scene data" in verdict.evidence


def test_no_clear_gain_is_the_margin_version_of_better():
    data = _data(_runs(_pair(-0.2)))            # a ≈ 17 % gain, clearly resolved
    assert no_clear_gain("new", "base", margin=0.05)(data).status == FAILS
    assert no_clear_gain("new", "base", margin=0.5)(data).status == HOLDS
    assert no_clear_gain("base", "new", margin=0.0)(data).status == HOLDS   # = better("new", "base")
    same = _data(_runs(_pair(0.0, noise=0.0)))
    assert no_clear_gain("new", "base", margin=0.0)(same).status == UNRESOLVED
    assert no_clear_gain("new", "other")(same).status == NOT_RUN


def test_all_of_holds_only_when_every_part_holds():
    data = _data(_runs(_pair(-0.2, target="waymo")))
    holds, fails = better("new", "base", target="waymo"), better("base", "new", target="waymo")
    assert all_of(holds, holds)(data).status == HOLDS
    assert all_of(holds, fails)(data).status == FAILS
    assert all_of(holds, better("new", "absent", target="waymo"))(data).status == NOT_RUN


def test_every_target_best_of_and_domain_shift():
    cells = _pair(-0.2, target="waymo")
    for key, extra in _pair(0.3, target="argoverse").items():
        cells[key].update(extra)
    data = _data(_runs(cells))
    assert better_on_every_target("new", "base")(data).status == FAILS          # worse on Argoverse
    assert better_on_every_target("new", "base", targets=("waymo",))(data).status == HOLDS
    assert best_of("new", "", targets=("waymo",))(data).status == HOLDS
    assert best_of("new", "", targets=("waymo",), worst=True)(data).status == FAILS
    assert domain_shift("base", "waymo", ("argoverse",))(data).status == UNRESOLVED   # same scenes' level
    assert domain_shift("new", "waymo", ("argoverse",))(data).status == HOLDS         # 1.1 vs 1.6


def _gated(baseline_level: float | None) -> list:
    """Table 2 style: bev_planner (and blind, unless None) on the source; a clear gain on Waymo."""
    base = _scene_effect()
    cells = {}
    for seed in (0, 1):
        cells[("bev_planner", seed)] = {"nuscenes_boston": baseline_level * base if baseline_level else base,
                                        "waymo": base}
        cells[("new", seed)] = {"waymo": base - 0.3}
        if baseline_level is not None:
            cells[("blind", seed)] = {"nuscenes_boston": base}
    claims = [c for c in CLAIMS if c.table == "pseudo_labeling" and c.gate]
    claims.append(Claim("pseudo_labeling", "new beats the baseline", better("new", "bev_planner", target="waymo")))
    return judge(claims, _data(_runs(cells)))


def test_image_gate_gates_the_tables_verdicts():
    gate, claim = _gated(0.5)                       # the planner halves the blind error
    assert gate.status == HOLDS and "−50 %" in gate.evidence.replace("-", "−")
    assert claim.status == HOLDS and not claim.reason
    gate, claim = _gated(0.9)                       # only 10 % better than blind: the gate fails
    assert gate.status == FAILS
    assert claim.status == UNRESOLVED and claim.reason.startswith('gate "Image gate" fails: nS-Boston ADE')
    gate, claim = _gated(None)                      # no blind row
    assert gate.status == NOT_RUN and "blind" in gate.evidence
    assert claim.status == UNRESOLVED and claim.reason.startswith('gate "Image gate" not run')


def test_image_gate_margin_is_resolved_on_the_ratio():
    base = _scene_effect()
    cells = {("bev_planner", 0): {"nuscenes_boston": 0.8 * base}, ("blind", 0): {"nuscenes_boston": base}}
    assert image_gate("bev_planner")(_data(_runs(cells))).status == UNRESOLVED   # exactly at 0.8 ×


def test_resolution_states_the_smallest_resolvable_difference():
    cells = {("bev_planner" if row == "base" else row, seed): c for (row, seed), c in _pair(-0.1).items()}
    text = resolution("pseudo_labeling", _data(_runs(cells)))
    assert text.startswith("Waymo ADE 0.0") and "3 seeds × 40 scenes" in text and "between bev_planner" in text
    assert resolution("pseudo_labeling", TableData(pd.DataFrame(columns=["row"]))) is None


def test_scenes_are_logged_under_the_metric_prefixes(tmp_path):
    """cell_log's scenes.json: {prefix: the evaluate stage's scenes.json}, stages without one skipped."""
    for ref, payload in (("e1", {"all": {"s1": {"ade": 1.0, "n": 2}}}), ("stats", None)):
        (tmp_path / ref).mkdir()
        if payload:
            (tmp_path / ref / "scenes.json").write_text(json.dumps(payload))
    node = lambda ref: SimpleNamespace(ref=ref)  # noqa: E731
    cell = SimpleNamespace(plan=SimpleNamespace(metrics={"waymo": [node("e1")], "nuscenes_boston": node("stats")}))
    cache = SimpleNamespace(path=lambda ref: tmp_path / ref)
    assert cell_scenes(cell, cache) == {"waymo": {"all": {"s1": {"ade": 1.0, "n": 2}}}}


def _paper_data(table: str) -> TableData:
    """The paper's numbers of a table as one exact 'seed' without per-scene data."""
    cells = paper_cells(BY_NAME[table], load_paper())
    return TableData(cells.rename(columns={"value": "mean"}).assign(std=math.nan, n=1))


def test_every_claim_holds_on_the_papers_numbers():
    """The paper prints no blind or grey row (gates, controls), no source-val number (domain
    shift, a control) and no numbers for Fig. 7 (hours): those are not run; every other claim holds."""
    for table in dict.fromkeys(c.table for c in CLAIMS):
        claims = [c for c in CLAIMS if c.table == table]
        for claim, verdict in zip(claims, judge(claims, _paper_data(table))):
            unprinted = claim.gate or claim.control or table == "hours"
            assert verdict.status == (NOT_RUN if unprinted else HOLDS), (claim.text, verdict)


def _day_night_runs(night_offset: float, seeds=(0, 1, 2)) -> pd.DataFrame:
    """bev_planner runs with 30 day and 12 night scenes per target (disjoint scenes)."""
    rng, records = np.random.default_rng(3), []
    for seed in seeds:
        rec = {"run_id": f"b-{seed}", "start_time": seed, "tags.row": "bev_planner", "tags.seed": str(seed),
               "tags.profile": "smoke", "tags.data": "synthetic", "scenes": {}}
        for target in ("nuscenes_singapore", "waymo"):
            rec["scenes"][target] = {}
            for subset, n, offset in (("day", 30, 0.0), ("night", 12, night_offset)):
                values = 1.0 + offset + 0.1 * rng.standard_normal(n)
                rec[f"metrics.{target}/{subset}/ade"] = float(values.mean())
                rec["scenes"][target][subset] = {f"{subset}-{i}": {"ade": float(v), "n": 8}
                                                 for i, v in enumerate(values)}
        records.append(rec)
    return pd.DataFrame(records)


@pytest.mark.parametrize("offset, status", [(0.5, HOLDS), (-0.5, FAILS), (0.0, UNRESOLVED)])
def test_night_harder_compares_disjoint_day_and_night_scenes(offset, status):
    data = _data(_day_night_runs(offset), BY_NAME["harsh"])
    verdict = night_harder("bev_planner", ("nuscenes_singapore", "waymo"))(data)
    assert verdict.status == status, verdict
    assert "Day" in verdict.evidence or "day" in verdict.evidence


def _relit_runs(night_offset: float, seeds=(0, 1, 2)) -> pd.DataFrame:
    """bev_planner runs on relit twins: the same 40 scenes per target at day and at night, whose
    drives differ far more (sd 0.3) than the light does (the offset)."""
    rng, records = np.random.default_rng(4), []
    for seed in seeds:
        rec = {"run_id": f"b-{seed}", "start_time": seed, "tags.row": "bev_planner", "tags.seed": str(seed),
               "tags.profile": "smoke", "tags.data": "synthetic", "scenes": {}}
        for target in ("nuscenes_singapore", "waymo"):
            day = _scene_effect(seed) + 0.02 * rng.standard_normal(SCENES)
            for light, values in (("day", day), ("night", day + night_offset + 0.02 * rng.standard_normal(SCENES))):
                rec[f"metrics.{target}_{light}/all/ade"] = float(values.mean())
                rec["scenes"][f"{target}_{light}"] = {"all": {f"{target}-val-{i:05d}": {"ade": float(v), "n": 8}
                                                              for i, v in enumerate(values)}}
        records.append(rec)
    return pd.DataFrame(records)


@pytest.mark.parametrize("offset, status", [(0.05, HOLDS), (-0.05, FAILS), (0.0, UNRESOLVED)])
def test_night_harder_pairs_the_scenes_of_relit_twins(offset, status):
    """A 5 % night effect under a 30 % scene spread: resolved scene by scene, not by the subsets."""
    data = _data(_relit_runs(offset), BY_NAME["harsh"])
    verdict = night_harder("bev_planner", ("nuscenes_singapore", "waymo"))(data)
    assert verdict.status == status, verdict
    assert "relit day" in verdict.evidence and "40 scenes" in verdict.evidence
    a = (("bev_planner", "waymo_day"), ("bev_planner", "waymo_night"))
    assert compare(data, *a).interval.hi - compare(data, *a).interval.lo > \
        2 * (compare(data, *a, paired=True).interval.hi - compare(data, *a, paired=True).interval.lo)
