"""The report on crafted runs: mean ± std, best marked, paper beside, notes, claims, no runs."""
from __future__ import annotations

import shutil

import pandas as pd
import pytest

from conftest import tables_root
from selfd.errors import SelfdError
from selfd.cli.report import command as main
from selfd.report.aggregate import latest_per_cell
from selfd.report.build import build_report
from selfd.report.claims import CLAIMS, HOLDS, NOT_RUN
from selfd.report.table_conf import load_specs
from selfd.report.curves import plot_hours_curve
from selfd.report.table_conf import TABLE_DIR
from selfd.tracking import Tracker

# Table 1 ADE per seed: single-branch is best (so "multi-branch beats single-branch" fails),
# the BEV planner beats CIL (holds); bev_none has one seed only (no ± shown). On the source's
# val split the BEV planner is far better than the blind control (the image gate holds).
ADE = {"cil_baseline": [1.9, 2.1], "bev_none": [4.1], "bev_command": [3.5, 3.7],
       "bev_speed": [1.4, 1.5], "bev_command_speed": [1.1, 1.2], "bev_single_branch": [1.0, 1.0],
       "blind": [2.5, 2.6]}
SOURCE_ADE = {"bev_command_speed": [1.0, 1.1], "blind": [3.0, 3.1]}
TAGS = {"profile": "smoke", "data": "synthetic"}
TABLE_CONF = """name: architecture
rows: {blind: [], cil_baseline: [], bev_none: [], bev_command: [], bev_speed: [], bev_command_speed: [],
       bev_single_branch: []}
columns: [{target: nuscenes_singapore, subset: all}]
metrics: [ade, fde]
report: {label: Table 1, order: 1, paper: architecture, target: nuscenes_singapore}
"""


def with_project_tables(folder) -> None:
    """The project's tables (conf/table) into `folder`, but for those already there."""
    for path in TABLE_DIR.glob("*.yaml"):
        if not (folder / path.name).exists():
            shutil.copy(path, folder / path.name)


def _log(tracker, parent, name, tags, metrics, params=None):
    with tracker.cell(parent, name, params or {"profile": {"backbone": "resnet18"}}, {**TAGS, **tags}) as run:
        run.log_metrics(metrics)


def _log_tables(uri):
    arch = Tracker(uri, "selfd/architecture")
    parent = arch.start_sweep("sweep")
    for row, values in ADE.items():
        for seed, ade in enumerate(values):
            source = {"nuscenes_boston/all/ade": SOURCE_ADE[row][seed]} if row in SOURCE_ADE else {}
            _log(arch, parent, f"{row}/{seed}", {"row": row, "seed": seed, "cell_key": f"{row}-{seed}"},
                 {"nuscenes_singapore/all/ade": ade, "nuscenes_singapore/all/fde": 2 * ade,
                  "nuscenes_singapore/night/ade": 9.0, **source})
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
    root, uri = tables_root(tmp_path_factory, "report", TABLE_CONF)  # Table 1 with our rows and FDE
    with_project_tables(root / "tables")
    _log_tables(uri)
    build_report(uri, root / "reports", root / "tables", profile="paper")
    written = build_report(uri, root / "reports", root / "tables", profile="smoke")
    return root / "reports" / "smoke", written


def test_table_cells_mean_std_best_and_paper(report):
    out, written = report
    md = (out / "architecture.md").read_text()
    assert "| cil_baseline " in md and "2.00 ± 0.14 (1.86)" in md           # 99.0 of the FAILED run left out
    assert "4.10 (4.77)" in md and "4.10 ±" not in md                         # one seed: no std
    assert "**1.00 ± 0.00** (1.21)" in md and md.count("**1.00 ± 0.00**") == 1  # best ADE of the column
    assert "**2.00 ± 0.00** (–)" in md            # FDE: declared by the table, not in the paper
    assert "9.00" not in md                                                  # undeclared subset column
    assert "seeds 0, 1 · runs 13" in md and "profile smoke · data synthetic world 0" in md
    assert "Scaled-down setting: profile smoke (profile.backbone=resnet18)" in md
    assert "must not be mistaken" in md
    tex = (out / "architecture.tex").read_text()
    single = tex[tex.index(r"bev\_single\_branch & "):].splitlines()[:2]  # ours, then the paper's below
    assert single[0].split(" & ")[3] == r"\textbf{1.00 $\pm$ 0.00}" and r"{\footnotesize (1.21)}" in single[1]
    assert "not the paper's setting" in tex and r"2.00 $\pm$ 0.14" in tex and tex.isascii()
    assert {p.name for p in written} >= {"architecture.md", "architecture.tex", "index.md", "hours.png"}


def test_profiles_are_never_mixed(report):
    """Each profile its own folder (the default, laptop, has no runs: nothing at the top)."""
    assert "4.50" not in (report[0] / "architecture.md").read_text()
    paper = (report[0].parent / "paper" / "architecture.md").read_text()
    assert "## profile paper · data real" in paper and "profile smoke" not in paper
    assert "4.50 (4.77)" in paper and "runs 1" in paper
    assert "Scaled-down" not in paper and "synthetic world" not in paper
    assert not (report[0].parent / "architecture.md").exists()


def test_counts_table(report):
    md = (report[0] / "harsh_statistics.md").read_text()
    assert "| Waymo " in md and "20 (150)" in md and "3 (28)" in md and "– (383)" in md
    assert "**" not in md.split("| row")[1]  # counts have no best


def test_claims_in_the_index(report):
    index = (report[0] / "index.md").read_text()
    claims = [line for line in index.splitlines() if ": **" in line]
    assert len(claims) >= len(CLAIMS)
    cil = [line for line in claims if line.startswith("- Table 1: ") and "beats the CIL baseline" in line]
    assert len(cil) == 1 and f"**{HOLDS}**" in cil[0] and "(smoke, synthetic world 0)" in cil[0]
    table2 = [line for line in claims if line.startswith("- Table 2: ")]
    assert table2 and all(f"**{NOT_RUN}**" in line for line in table2)
    assert "[Table 2: Pseudo-Labeling Approaches](pseudo_labeling.md)" in index and "no runs yet" in index
    assert "profile `smoke`" in index and "4.50" not in index  # the paper-profile run: its own index
    row = next(line for line in index.splitlines() if line.startswith("| Table 1 ") and "beats the CIL" in line)
    assert f"**{HOLDS}** +" in row and "| +39 % " in row  # ours, then the paper's effect (1.14 vs 1.86)
    assert "![claims at a glance](claims.png)" in index and (report[0] / "claims.png").read_bytes()[:4] == b"\x89PNG"


def test_hours_table_and_curve(report):
    out = report[0]
    assert (out / "hours.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "hours.md").read_text()
    assert "![" in md and "| 1 h " in md and md.index("| 1 h ") < md.index("| 10 h ")


def test_no_runs_yet(tmp_path):
    uri = f"sqlite:///{tmp_path}/absent.db"
    (tmp_path / "tables").mkdir()
    with pytest.raises(SelfdError, match="no table to report"):  # an empty table folder: one line
        main([f"tracking_uri={uri}", f"out={tmp_path}/reports", f"table_dir={tmp_path}/tables"])
    with_project_tables(tmp_path / "tables")
    main([f"tracking_uri={uri}", f"out={tmp_path}/reports", f"table_dir={tmp_path}/tables"])
    arch = (tmp_path / "reports" / "architecture.md").read_text()
    assert "No runs yet" in arch and "| bev_command_speed | yes | yes | 1.14 |" in " ".join(arch.split())
    assert "±" not in arch and "No runs yet" in (tmp_path / "reports" / "architecture.tex").read_text()
    index = (tmp_path / "reports" / "index.md").read_text()
    assert index.count("no runs yet") == len(load_specs()) and index.count(f"**{NOT_RUN}**") == len(CLAIMS)
    assert f"**{HOLDS}**" not in index
    assert not (tmp_path / "absent.db").exists()
    with pytest.raises(SelfdError, match="unknown option"):
        main(["tracking=x"])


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


def test_setting_notes_state_the_recipes_departures_from_the_paper():
    from selfd.report.render import departures, setting_notes
    ours = pd.DataFrame({"params.train.lr_schedule": ["cosine"], "params.train.augment.zoom": ["0.34"],
                         "params.train.augment.shift": ["0.0"], "params.model.pretrained": ["None"]})
    found = departures(ours)
    assert len(found) == 3 and "cosine" in found[0] and "zoom 0.34" in found[1] and "shift" not in found[1]
    assert "ImageNet" in found[2] and any(n.startswith("Departures") for n in setting_notes("laptop", "synthetic", ours))
    papers = pd.DataFrame({"params.train.lr_schedule": ["constant"], "params.train.augment.zoom": ["0.0"],
                           "params.model.pretrained": ["/w/resnet34.pt"]})
    assert departures(papers) == [] and departures(pd.DataFrame()) == []
    assert departures(ours.assign(**{"tags.stage.statistics": ["k"]})) == []         # no planner in the table
    assert len(departures(ours.assign(**{"tags.stage.evaluate.waymo": ["k"]}))) == 3


def test_the_setting_lists_a_knobs_numeric_values_in_order():
    from selfd.report.render import setting_details
    runs = pd.DataFrame({"params.profile.web_hours": ["10.0", "1.0", "3.0", "100.0"],
                         "params.profile.backbone": ["resnet18_w16", "resnet18", "resnet18", "resnet18"]})
    assert setting_details(runs) == "profile.backbone=resnet18|resnet18_w16, profile.web_hours=1.0|3.0|10.0|100.0"


def test_a_note_says_when_the_runs_stages_came_from_several_cpus():
    from selfd.report.render import cpu_note, setting_notes
    one = pd.DataFrame({"tags.stage_cpus": ["AMD EPYC (AVX512)", "AMD EPYC (AVX512),unknown", None]})
    assert cpu_note(one) == "" and cpu_note(pd.DataFrame()) == ""  # one CPU, or none recorded
    two = pd.DataFrame({"tags.stage_cpus": ["AMD EPYC (AVX512)", "Intel Xeon (AVX2),AMD EPYC (AVX512)"]})
    note = cpu_note(two)
    assert note.startswith("Stages computed on 2 CPU models: AMD EPYC (AVX512) (2 runs), Intel Xeon (AVX2) (1 run)")
    assert note in setting_notes("laptop", "synthetic", two)


def test_a_note_says_when_the_runs_mix_versions_of_a_stage():
    from selfd.report.render import setting_notes, version_note
    same = pd.DataFrame({"tags.stage_versions": ["evaluate=4,train=2", "evaluate=4,prepare=1", None]})
    assert version_note(same) == "" and version_note(pd.DataFrame()) == ""  # one version each, or none recorded
    mixed = same.assign(**{"tags.stage_versions": ["evaluate=3,train=2", "evaluate=4,train=1", "evaluate=4"]})
    note = version_note(mixed)
    assert note.startswith("Runs computed with several versions of a stage: evaluate v3 (1 run), v4 (2 runs); "
                           "train v1 (1 run), v2 (1 run).")
    assert note in setting_notes("laptop", "synthetic", mixed)
