"""Worlds as a level of the experiment: runs of each world draw (data.seed) are their own group,
claims pool them (worlds, then seeds, then scenes), and say whether they replicate."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from test_claims import SCENES, _scene_effect

from selfd.report import intervals
from selfd.report.build import evaluate_claims
from selfd.report.claims import FAILS, HOLDS, POOLED, UNRESOLVED, Claim, better, replicates, Verdict
from selfd.report.layouts import BY_NAME
from selfd.report.paper import load_paper
from selfd.report.tables import table_report

TARGET = "nuscenes_singapore"


def _world_runs(offsets: dict[int, float], seeds=(0, 1, 2), noise: float = 0.03) -> pd.DataFrame:
    """Rows bev_planner and finetuned_whatif_uniform (bev_planner + the world's offset) in each
    world draw, on SCENES scenes of their own (each world has its own eval scenes)."""
    rng, records = np.random.default_rng(5), []
    for world, offset in offsets.items():
        base = _scene_effect(world)
        for row, shift in (("bev_planner", 0.0), ("finetuned_whatif_uniform", offset)):
            for seed in seeds:
                values = base + shift + noise * rng.standard_normal(SCENES)
                scenes = {f"w{world}-{i:03d}": {"ade": float(v), "n": 3} for i, v in enumerate(values)}
                records.append({"run_id": f"{row}-{world}-{seed}", "start_time": len(records), "tags.row": row,
                                "tags.seed": str(seed), "tags.profile": "laptop", "tags.data": "synthetic",
                                "params.data.seed": str(world), "params.seed": str(seed),
                                f"metrics.{TARGET}/all/ade": float(values.mean()), "scenes": {TARGET: {"all": scenes}}})
    return pd.DataFrame(records)


CLAIM = Claim("pseudo_labeling", "SelfD beats the baseline", better("finetuned_whatif_uniform", "bev_planner"))


def _verdicts(offsets) -> dict[str, Verdict]:
    report = table_report(BY_NAME["pseudo_labeling"], load_paper(), runs=_world_runs(offsets))
    return {group: v for _, group, v in evaluate_claims({"pseudo_labeling": report}, [CLAIM])}


def test_each_world_is_a_group_and_the_pool_resamples_worlds():
    verdicts = _verdicts({0: -0.10, 1: -0.12, 2: -0.08})
    assert list(verdicts) == ["laptop, synthetic world 0", "laptop, synthetic world 1", "laptop, synthetic world 2",
                              f"laptop, synthetic {POOLED}"]
    pooled = verdicts[f"laptop, synthetic {POOLED}"]
    assert all(v.status == HOLDS for v in verdicts.values()) and "3 worlds: 3 seeds × 40 scenes" in pooled.evidence
    assert replicates(list(verdicts.items())) == "yes"
    one = verdicts["laptop, synthetic world 0"].effects[0]
    assert pooled.effects[0].hi - pooled.effects[0].lo > one.hi - one.lo  # few worlds: a wider interval


def test_worlds_that_disagree_leave_the_pool_unresolved():
    verdicts = _verdicts({0: -0.15, 1: 0.15, 2: -0.02})
    statuses = [v.status for g, v in verdicts.items() if POOLED not in g]
    assert statuses[:2] == [HOLDS, FAILS] and replicates(list(verdicts.items())) == "no"
    assert verdicts[f"laptop, synthetic {POOLED}"].status == UNRESOLVED


def test_one_world_has_no_pool_and_no_replication_verdict():
    verdicts = _verdicts({1: -0.1})
    assert list(verdicts) == ["laptop, synthetic world 1"] and replicates(list(verdicts.items())) == ""


def test_pooled_interval_covers_the_truth_and_widens_for_few_worlds():
    rng = np.random.default_rng(0)
    truth, cells = -0.1, []
    for w in range(3):
        base = 1 + 0.3 * rng.random((2, 30))
        effect = truth + 0.03 * rng.standard_normal()  # worlds differ a little in the effect itself
        a = intervals.cell(base + effect + 0.02 * rng.standard_normal((2, 30)), np.full((2, 30), 4.0))
        cells.append((a, intervals.cell(base, np.full((2, 30), 4.0)), True))
    iv = intervals.pooled(cells)
    assert iv.lo < truth < iv.hi and iv.method == "world bootstrap"
    assert iv.hi - iv.lo > 2 * 1.96 * iv.se  # t(2) x sqrt(3/2), not the normal quantile
    assert iv.diff == pytest.approx(np.mean([intervals.bootstrap(a, b).diff for a, b, _ in cells]))


def test_the_hours_curve_draws_each_world(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    from selfd.report.curves import hours_figure
    runs = pd.DataFrame([{"run_id": f"{w}-{h}-{s}", "start_time": i, "tags.row": f"hours_{h}", "tags.seed": str(s),
                          "tags.hours": str(h), "tags.profile": "laptop", "tags.data": "synthetic",
                          "params.data.seed": str(w), "params.profile.web_hours": str(h),
                          f"metrics.{TARGET}/all/ade": 1.0 + w, f"metrics.{TARGET}/all/fde": 2.0}
                         for i, (w, h, s) in enumerate((w, h, s) for w in (0, 1) for h in (1.0, 10.0) for s in (0, 1))])
    from selfd.report.aggregate import resolve_variants
    fig = hours_figure(resolve_variants(runs, BY_NAME["hours"])[0], paper=(10.0, 100.0))  # as the report draws it
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "nS-Singapore (synthetic world 0)" in labels and "nS-Singapore (synthetic world 1)" in labels
    assert fig.legends[0].get_title().get_text() == "laptop"  # what every line shares, said once
