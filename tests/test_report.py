"""The report on crafted runs: mean ± std, best marked, paper beside, notes, claims, no runs."""
from __future__ import annotations

import pandas as pd
import pytest

from selfd.errors import SelfdError
from selfd.report.__main__ import main
from selfd.report.aggregate import latest_per_cell
from selfd.report.build import build_report
from selfd.report.claims import (CLAIMS, FAILS, HOLDS, NOT_RUN, best_of, better, better_on_every_target,
                                 domain_shift, falls_with_hours, largest_gain_at,
                                 no_clear_gain)
from selfd.report.curves import plot_hours_curve
from selfd.tracking import Tracker

# Table 1 ADE per seed: single-branch is best (so "multi-branch beats single-branch" fails),
# the BEV planner beats CIL (holds); bev_none has one seed only (no ± shown).
ADE = {"cil_baseline": [1.9, 2.1], "bev_none": [4.1], "bev_command": [3.5, 3.7],
       "bev_speed": [1.4, 1.5], "bev_command_speed": [1.1, 1.2], "bev_single_branch": [1.0, 1.0]}
TAGS = {"profile": "smoke", "data": "synthetic"}
TABLE_CONF = """name: architecture
rows: {cil_baseline: [], bev_none: [], bev_command: [], bev_speed: [], bev_command_speed: [],
       bev_single_branch: []}
columns: [{target: nuscenes_singapore, subset: all}]
metrics: [ade, fde]
"""


def _log(tracker, parent, name, tags, metrics, params=None):
    with tracker.cell(parent, name, params or {"profile": {"backbone": "resnet18"}}, {**TAGS, **tags}) as run:
        run.log_metrics(metrics)


def _log_tables(uri):
    arch = Tracker(uri, "selfd/architecture")
    parent = arch.start_sweep("sweep")
    for row, values in ADE.items():
        for seed, ade in enumerate(values):
            _log(arch, parent, f"{row}/{seed}", {"row": row, "seed": seed, "cell_key": f"{row}-{seed}"},
                 {"nuscenes_singapore/all/ade": ade, "nuscenes_singapore/all/fde": 2 * ade,
                  "nuscenes_singapore/night/ade": 9.0})
    with pytest.raises(RuntimeError):  # a FAILED cell: its absurd number must not count
        tags = {**TAGS, "row": "cil_baseline", "seed": 5, "cell_key": "x"}
        with arch.cell(parent, "broken", {}, tags) as run:
            run.log_metrics({"nuscenes_singapore/all/ade": 99.0})
            raise RuntimeError("died")
    _log(arch, parent, "paper_run", {"row": "bev_none", "seed": 0, "cell_key": "p", "profile": "paper",
                                     "data": "real"}, {"nuscenes_singapore/all/ade": 4.5})
    arch.end_sweep(parent)
    stats = Tracker(uri, "selfd/harsh_statistics")
    parent = stats.start_sweep("sweep")
    _log(stats, parent, "waymo", {"row": "waymo", "cell_key": "w"},
         {"waymo/all/total_scenes": 20, "waymo/all/night_scenes": 3, "waymo/all/rainy_scenes": 2})
    hours = Tracker(uri, "selfd/hours")
    parent = hours.start_sweep("sweep")
    for h in (1, 3, 10):
        for seed in (0, 1):
            tags = {"row": f"hours_{h}", "hours": h, "seed": seed, "cell_key": f"{h}{seed}"}
            _log(hours, parent, f"h{h}", tags, {"nuscenes_singapore/all/ade": 2 - 0.1 * h + 0.02 * seed,
                                                "nuscenes_singapore/all/fde": 4 - 0.2 * h})


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    (root / "tables").mkdir()
    (root / "tables" / "architecture.yaml").write_text(TABLE_CONF)
    uri = f"sqlite:///{root}/mlflow.db"
    _log_tables(uri)
    written = build_report(uri, root / "reports", root / "tables")
    return root / "reports", written


def test_table_cells_mean_std_best_and_paper(report):
    out, written = report
    md = (out / "architecture.md").read_text()
    assert "| cil_baseline " in md and "2.00 ± 0.14 (1.86)" in md           # 99.0 of the FAILED run left out
    assert "4.10 (4.77)" in md and "4.10 ±" not in md                         # one seed: no std
    assert "**1.00 ± 0.00** (1.21)" in md and md.count("**1.00 ± 0.00**") == 1  # best ADE of the column
    assert "**2.00 ± 0.00** (–)" in md            # FDE: declared by the table, not in the paper
    assert "9.00" not in md                                                  # undeclared subset column
    assert "seeds 0, 1 · runs 11" in md and "profile smoke · data synthetic" in md
    assert "Scaled-down setting: profile smoke (profile.backbone=resnet18)" in md
    assert "must not be mistaken" in md
    tex = (out / "architecture.tex").read_text()
    assert r"\textbf{1.00 $\pm$ 0.00} (1.21)" in tex and r"bev\_single\_branch" in tex
    assert "must not be mistaken" in tex and r"2.00 $\pm$ 0.14 (1.86)" in tex
    assert {p.name for p in written} >= {"architecture.md", "architecture.tex", "index.md", "hours.png"}


def test_groups_are_never_mixed(report):
    md = (report[0] / "architecture.md").read_text()
    paper_section = md.split("## profile paper · data real")[1].split("## profile smoke")[0]
    assert "4.50 (4.77)" in paper_section and "runs 1" in paper_section
    assert "Scaled-down" not in paper_section and "synthetic world" not in paper_section


def test_counts_table(report):
    md = (report[0] / "harsh_statistics.md").read_text()
    assert "| Waymo " in md and "20 (150)" in md and "3 (28)" in md and "– (383)" in md
    assert "**" not in md.split("| row")[1]  # counts have no best


def test_claims_in_the_index(report):
    index = (report[0] / "index.md").read_text()
    lines = {line.split(": **")[0]: line for line in index.splitlines() if ": **" in line}
    cil = lines["- Table 1: The learned BEV planner (bev_command_speed) beats the CIL baseline"]
    assert f"**{HOLDS}**" in cil
    multi = lines["- Table 1: Multi-branch beats single-branch"]
    assert f"**{FAILS}** (smoke, synthetic)" in multi
    assert "bev_command_speed 1.15 ± 0.07 vs bev_single_branch 1.00" in multi
    assert f"**{NOT_RUN}**" in lines["- Table 2: Fine-tuned what-if-uniform beats the baseline on every target"]
    assert f"**{HOLDS}**" in lines["- Figure 7: ADE falls with hours of pseudo-labeled video"]
    assert "[Table 2: Pseudo-Labeling Approaches](pseudo_labeling.md)" in index and "no runs yet" in index


def test_hours_table_and_curve(report):
    out = report[0]
    assert (out / "hours.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "hours.md").read_text()
    assert "![" in md and "| 1 h " in md and md.index("| 1 h ") < md.index("| 10 h ")


def test_no_runs_yet(tmp_path):
    uri = f"sqlite:///{tmp_path}/absent.db"
    (tmp_path / "tables").mkdir()
    main([f"tracking_uri={uri}", f"out={tmp_path}/reports", f"tables={tmp_path}/tables"])
    arch = (tmp_path / "reports" / "architecture.md").read_text()
    assert "No runs yet" in arch and "| bev_command_speed | yes | yes | 1.14 |" in " ".join(arch.split())
    assert "±" not in arch and "No runs yet" in (tmp_path / "reports" / "architecture.tex").read_text()
    index = (tmp_path / "reports" / "index.md").read_text()
    assert index.count("no runs yet") == 8 and index.count(f"**{NOT_RUN}**") == len(CLAIMS)
    assert f"**{HOLDS}**" not in index
    assert not (tmp_path / "absent.db").exists()
    with pytest.raises(SelfdError, match="unknown option"):
        main(["tracking=x"])


def _stats(rows):
    """Per-table stats rows (row, target, subset, metric, mean, std, n)."""
    return pd.DataFrame(rows, columns=["row", "target", "subset", "metric", "mean", "std", "n"])


def test_claim_checks_on_crafted_numbers():
    nan = float("nan")
    df = _stats([("a", "t1", "all", "ade", 1.0, 0.5, 2), ("b", "t1", "all", "ade", 1.2, 0.1, 2),
                 ("a", "t2", "all", "ade", 2.0, nan, 1), ("b", "t2", "all", "ade", 1.5, nan, 1),
                 ("a", "t1", "all", "sr", 30.0, nan, 1), ("b", "t1", "all", "sr", 20.0, nan, 1)])
    verdict = better("a", "b", "ade", "t1")(df)
    assert verdict.status == HOLDS and "within one std" in verdict.evidence
    assert better("a", "b", "sr", "t1")(df).status == HOLDS        # higher is better for SR
    assert better("a", "b", "ade", "t2")(df).status == FAILS
    assert better("a", "c", "ade", "t1")(df).status == NOT_RUN
    assert better_on_every_target("a", "b")(df).status == FAILS
    assert best_of("a", "", "ade", "t1")(df).status == HOLDS
    hours = _stats([(1.0, "t", "all", "ade", 2.0, 0.1, 2), (3.0, "t", "all", "ade", 2.1, 0.1, 2),
                    (10.0, "t", "all", "ade", 1.0, 0.1, 2)])
    assert falls_with_hours()(hours).status == FAILS
    assert falls_with_hours()(hours.iloc[:1]).status == NOT_RUN


def test_gain_claims_on_crafted_numbers():
    nan = float("nan")
    df = _stats([("new", "t1", "all", "ade", 1.00, 0.05, 3), ("base", "t1", "all", "ade", 1.02, 0.05, 3),
                 ("new", "t2", "all", "ade", 2.0, nan, 1), ("base", "t2", "all", "ade", 2.01, nan, 1),
                 ("new", "t1", "night", "ade", 1.0, nan, 1), ("base", "t1", "night", "ade", 2.0, nan, 1),
                 ("new", "t2", "night", "ade", 2.0, nan, 1), ("base", "t2", "night", "ade", 2.0, nan, 1)])
    assert no_clear_gain("new", "base")(df).status == HOLDS        # within std on t1, < 2 % on t2
    clear = df.copy()
    clear.loc[clear["row"].eq("new") & clear["subset"].eq("all") & clear["target"].eq("t2"), "mean"] = 1.5
    assert no_clear_gain("new", "base")(clear).status == FAILS
    assert no_clear_gain("new", "other")(df).status == NOT_RUN
    assert best_of("base", "", "ade", "t1", worst=True)(df).status == HOLDS
    night = largest_gain_at("new", "base", "night")(df)
    assert night.status == FAILS and "+50 % night" in night.evidence    # t2 has no gain at night
    assert largest_gain_at("new", "base", "night")(df[df["target"] == "t1"]).status == HOLDS
    assert largest_gain_at("new", "base", "rain")(df).status == NOT_RUN
    assert domain_shift("base", "t1", ("t2",))(df).status == HOLDS       # 1.02 at home, 2.01 away
    assert domain_shift("base", "t2", ("t1",))(df).status == FAILS
    assert domain_shift("base", "t3", ("t1",))(df).status == NOT_RUN


def test_hours_curve_from_synthetic_runs(tmp_path):
    runs = pd.DataFrame({"run_id": list("abcd"), "start_time": range(4), "tags.hours": ["1", "1", "10", "10"],
                         "tags.seed": ["0", "1", "0", "1"], "tags.profile": "smoke", "tags.data": "synthetic",
                         "metrics.waymo/all/ade": [2.0, 2.2, 1.0, 1.1],
                         "metrics.waymo/all/fde": [4.0, 4.4, 2.0, 2.2]})
    path = plot_hours_curve(runs, tmp_path / "curve.png")
    assert path.stat().st_size > 1000 and path.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(SelfdError, match="no runs"):
        plot_hours_curve(runs.drop(columns="tags.hours"), tmp_path / "none.png")


def test_latest_per_cell_drops_duplicates():
    runs = pd.DataFrame({"run_id": ["old", "new", "other_seed", "free"], "start_time": [1, 2, 3, 4],
                         "tags.cell_key": ["k", "k2", "k3", None], "tags.profile": "laptop",
                         "tags.data": "synthetic", "tags.row": ["r", "r", "r", None],
                         "tags.seed": ["0", "0", "1", None]})
    assert sorted(latest_per_cell(runs)["run_id"]) == ["free", "new", "other_seed"]
