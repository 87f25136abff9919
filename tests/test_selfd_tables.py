"""Tables 2, 3, 4/8, 6 and the hours curve at the smoke profile, through stages, cache, MLflow
and the report; and the recipe's graph: one shared teacher, no target frame before evaluation."""
from __future__ import annotations

import json

import pytest
from test_sweep import SMOKE, count, runs

from selfd.report.build import build_report
from selfd.report.table_conf import load_spec
from selfd.stages import Cache
from selfd.sweep.cells import expand
from selfd.train.checkpoint import load_checkpoint

TABLES = ("pseudo_labeling", "harsh", "iterations", "hours", "initial_dataset")
# Tables 4/8 run the same recipe from each of three labelled sources: one source (Waymo, the rig
# least like nS-Boston's) covers it; the other two would add 34 of the module's 139 stages.
ROWS = {"initial_dataset": ("waymo/bev_planner", "waymo/pretrained", "waymo/finetuned")}


def rows_run(table: str) -> list[str]:
    return list(ROWS.get(table) or load_spec(table).rows)


@pytest.fixture(scope="module")
def smoke_sweeps(module_sweeps):
    """Every table swept once into one cache and database: {table: SweepResult}, the root."""
    sweeps = [[f"+table={t}", *SMOKE, *([f"rows=[{','.join(ROWS[t])}]"] if t in ROWS else [])] for t in TABLES]
    results, root = module_sweeps("selfd_tables", sweeps)
    return dict(zip(TABLES, results)), root


def _cells(table: str):
    return expand([f"+table={table}", *SMOKE])


def test_every_row_reads_one_teacher_and_no_target_frame_before_evaluation():
    cells = _cells("pseudo_labeling")
    by_row = {c.row: c for c in cells}
    teacher = by_row["bev_planner"].plan.nodes["train"].ref
    for cell in cells:
        nodes = cell.plan.nodes
        if "teacher" in nodes:
            assert nodes["teacher"].ref == teacher
        if cell.row == "oracle_target":  # the ceiling reads each target's labelled train split, by design
            assert {n.inputs["data"] for r, n in nodes.items() if r.startswith("train.")} == {
                nodes[f"prepare.{t}.train"].ref for t in cell.config["targets"]}
            continue
        # what learns or makes labels: the odometry of the web video too (no_whatif, vo)
        learning = [n for n in nodes.values() if n.stage in ("train", "label", "odometry")]
        read = {ref for n in learning for ref in n.inputs.values()}
        allowed = {nodes["prepare.nuscenes_boston.train"].ref} | {n.ref for n in learning}
        allowed |= {nodes[r].ref for r in nodes if r == "prepare.web.train"}
        assert read <= allowed, f"{cell.row} trains on {read - allowed}"
    assert by_row["finetuned_fixmatch"].plan.nodes["train"].inputs.keys() == {"data", "unlabelled"}
    assert "teacher" not in by_row["finetuned_vo"].plan.nodes["label.1"].inputs
    vo = by_row["finetuned_vo"].plan.nodes
    assert vo["odometry"].inputs == {"frames": vo["prepare.web.train"].ref}
    assert "prior" in by_row["finetuned_whatif_prior"].plan.nodes["label.1"].inputs


def test_the_capacity_tables_narrow_rows_are_fig_7s_and_its_wide_rows_widen_every_training():
    hours = {c.row: c for c in _cells("hours")}
    capacity = {c.row: c for c in _cells("capacity")}
    for level in ("low", "mid", "high"):
        narrow, wide = capacity[f"narrow_{level}"].plan.nodes, capacity[f"wide_{level}"].plan.nodes
        assert {r: n.ref for r, n in narrow.items()} == {r: n.ref for r, n in hours[f"hours_{level}"].plan.nodes.items()}
        assert wide["prepare.web.train"].ref == narrow["prepare.web.train"].ref  # the same web video
        for ref in ("teacher", "pretrain.1", "finetune.1"):
            assert wide[ref].ref != narrow[ref].ref
        assert capacity[f"wide_{level}"].config["profile"]["backbone"] == "resnet18_w32"
        assert capacity[f"narrow_{level}"].config["profile"]["backbone"] == "resnet18_w16"


def test_a_second_iteration_labels_with_the_first_fine_tuned_student():
    nodes = next(c for c in _cells("iterations") if c.row == "iter2_finetuned").plan.nodes
    assert nodes["label.2"].inputs["teacher"] == nodes["finetune.1"].ref
    assert nodes["pretrain.2"].inputs["labels"] == nodes["label.2"].ref
    assert nodes["finetune.2"].inputs["init"] == nodes["pretrain.2"].ref


def test_every_table_fills_every_column(smoke_sweeps):
    results, root = smoke_sweeps
    for table, result in results.items():
        assert not result.failed, result.failed
        parents, children = runs(root, table)
        spec = load_spec(table)
        assert sorted(r.data.tags["row"] for r in children) == sorted(rows_run(table))
        for run in children:
            assert run.info.status == "FINISHED"
            for target, subset, metric in spec.columns:
                if subset == "all":  # smoke val splits are too small to hold every condition
                    assert run.data.metrics[f"{target}/{subset}/{metric}"] >= 0, (table, run.info.run_name)
    hours = sorted(float(r.data.tags["hours"]) for r in runs(root, "hours")[1])
    assert hours == [0.5, 1.0, 1.5, 2.0, 2.5]  # the profile's three, then the table's two more


def test_tables_share_their_stages(smoke_sweeps):
    results, root = smoke_sweeps
    # Table 3's cells are Table 2's stages but for the relit twins: 4 prepares, their 4 roads, 9 rows x 4
    # evaluations (its ceilings' trainings too: a twin's oracle_target is its target's, trained on that train split)
    assert results["harsh"].counts.computed == 4 + 4 + 9 * 4
    iterations = results["iterations"].counts
    # iteration 2: label, pre-train, fine-tune; 3 targets x 2 students (the ceilings' stages are Table 2's)
    assert iterations.computed == 3 + 2 * 3
    cache = Cache(root / "cache")
    assert count(cache, "computed", "label") == 5 + 1 + 4 + 1  # Table 2 (truth_web too), iteration 2, hours, Waymo as source


def test_label_stage_records_what_it_kept_and_draws_the_what_if_figure(smoke_sweeps):
    _, root = smoke_sweeps
    run = next(r for r in runs(root, "pseudo_labeling")[1] if r.data.tags["row"] == "finetuned_whatif_uniform")
    assert run.data.metrics["label1/all/kept_fraction"] == 1.0  # the quality filter is off by default
    assert run.data.metrics["label1/all/labels"] == 10 * run.data.metrics["label1/all/frames"]
    from mlflow.tracking import MlflowClient
    names = {a.path for a in MlflowClient(f"sqlite:///{root / 'mlflow.db'}").list_artifacts(run.info.run_id)}
    assert "whatif.png" in names


def test_report_of_the_smoke_tables(smoke_sweeps, tmp_path):
    _, root = smoke_sweeps
    out = tmp_path / "smoke"  # a profile other than the default reports into its own folder
    written = {p.name for p in build_report(f"sqlite:///{root / 'mlflow.db'}", tmp_path, profile="smoke")}
    assert {"whatif.png", "hours.png", "pseudo_labeling.md", "initial_dataset.tex"} <= written
    assert (out / "whatif.png").read_bytes()[:4] == b"\x89PNG"
    assert not (tmp_path / "index.md").exists()  # the default profile's report is left alone
    index = (out / "index.md").read_text()
    assert "lowers the night ADE" in index  # smoke val splits (8 frames) may hold no night frame
    for claim in ("on every target", "without what-if", "worst pre-trained", "second iteration", "most hours"):
        line = next(ln for ln in index.splitlines() if claim in ln)
        assert "not run yet" not in line, line
    table = (out / "pseudo_labeling.md").read_text()
    assert "finetuned_whatif_uniform" in table and "whatif.png" in table


def test_pretraining_epochs_are_sized_by_frames_not_labels(smoke_sweeps):
    _, root = smoke_sweeps
    cache = Cache(root / "cache")
    cell = next(c for c in _cells("pseudo_labeling") if c.row == "pretrained_whatif_uniform")
    history = json.loads((cache.path(cell.plan.nodes["pretrain.1"].ref) / "history.json").read_text())
    frames = json.loads((cache.path(cell.plan.nodes["label.1"].ref) / "metrics.json").read_text())["all"]["frames"]
    profile = cell.config["profile"]
    assert history["steps"] == -(-profile["epochs"] * frames // profile["batch_size"])


def test_a_killed_pretraining_resumes_from_its_last_frames_sized_epoch(smoke_sweeps, tmp_path, monkeypatch):
    """Pre-training is one long loop epoch (S labels a frame): it writes last.pt after each
    frames-sized epoch, and a run killed after one resumes to the uninterrupted run's weights."""
    import selfd.stages.train as train_module
    from selfd.stages.registry import STAGES, StageContext
    from test_train import FailAt
    _, root = smoke_sweeps
    cache = Cache(root / "cache")
    node = next(c for c in _cells("pseudo_labeling") if c.row == "pretrained_whatif_uniform").plan.nodes["pretrain.1"]
    config = json.loads(json.dumps(node.config))
    config["train"]["epochs"] = 2  # smoke's one epoch would leave nothing between its ends
    inputs = {k: cache.path(ref) for k, ref in node.inputs.items()}
    frames = json.loads((inputs["labels"] / "metrics.json").read_text())["all"]["frames"]
    epoch = -(-frames // config["train"]["batch_size"])
    whole = config | {"train": config["train"] | {"checkpoint_every_steps": 10**6}}  # no save mid-run
    run = STAGES["train"].run  # seeded from the config, as the cache runs it
    run(whole, inputs, tmp_path / "whole", StageContext(threads=1))
    real = train_module.train
    monkeypatch.setattr(train_module, "train", lambda *a, **k: real(*a, **k, hooks=[FailAt(epoch + 1)]))
    with pytest.raises(RuntimeError, match=f"step {epoch + 1}"):
        run(config, inputs, tmp_path / "cut", StageContext(threads=1))
    assert load_checkpoint(tmp_path / "cut" / "last.pt")["step"] == epoch
    monkeypatch.setattr(train_module, "train", real)
    run(config, inputs, tmp_path / "cut", StageContext(threads=1))
    assert train_module.weights_digest(tmp_path / "cut") == train_module.weights_digest(tmp_path / "whole")


def test_table_times_counts_a_stage_shared_by_tables_once(smoke_sweeps):
    from benchmarks.table_times import stage_seconds
    _, root = smoke_sweeps
    where = [*SMOKE, f"cache_dir={root / 'cache'}"]
    alone = [stage_seconds([f"+table={t}", *where]) for t in ("pseudo_labeling", "harsh")]
    both, missing, _ = stage_seconds(["tables=pseudo_labeling,harsh", *where])
    assert not missing and not any(m for _, m, _ in alone)
    # Table 3's cells are Table 2's stages but for the relit twins: the union adds only those
    twins = {"prepare", "road", "evaluate"}
    assert sum(both.values()) < sum(sum(s.values()) for s, _, _ in alone)
    for stage in set(both) - twins:
        assert both[stage] == pytest.approx(alone[0][0][stage])


def test_hours_cost_reads_each_hours_point_from_the_cache(smoke_sweeps):
    from benchmarks.hours_cost import STEPS, hours_costs, table
    _, root = smoke_sweeps
    points = hours_costs([*SMOKE, f"cache_dir={root / 'cache'}"])
    assert [p["hours"] for p in points] == [0.5, 1.0, 1.5, 2.0, 2.5]
    assert [p["frames"] for p in points] == sorted({p["frames"] for p in points})  # more hours, more web frames
    for p in points:
        for step in [*STEPS, "evaluate"]:
            wall, peak = p[step]
            assert wall > 0 and peak > 100  # MiB of a process that has loaded torch
    rows = table(points).splitlines()
    assert len(rows) == 2 + 5 and rows[2].endswith("| 1.00x | 1.00x |")
