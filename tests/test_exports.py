"""Run exports and a report that never loses a committed table: exports round trip and merge,
the report rebuilds from them without the database, other profiles go to their own folder,
a changed config is its own variant row, and bad output paths fail in one line."""
from __future__ import annotations

import json
import shutil
import sys

import pandas as pd
import pytest
import yaml

from conftest import tables_root
from selfd.cli.base import run
from selfd.errors import SelfdError
from selfd.cli import report as report_cli
from selfd.cli import export as export_cli
from selfd.report.aggregate import config_diff, resolve_variants
from selfd.report.build import DEFAULT_PROFILE, TABLE_DIR, build_report
from selfd.report.layouts import BY_NAME
from selfd.tracking import Tracker, load_runs
from selfd.tracking.export import export_runs, read_export, read_exports, write_export, write_runs

TABLES = """name: architecture
rows: {cil_baseline: [], bev_command_speed: []}
columns: [{target: nuscenes_singapore, subset: all}]
metrics: [ade]
"""
SCENES = {"nuscenes_singapore": {"all": {"scene-0": {"ade": 1.0, "fde": 2.0, "coll": 0.0, "n": 8}}}}
LAYOUTS = [BY_NAME["architecture"], BY_NAME["pseudo_labeling"]]
# (table, row, seed, profile, lr, ADE): the lr=3e-4 run is a variant of bev_command_speed
RUNS = [("architecture", "bev_command_speed", 0, "laptop", "0.001", 1.0),
        ("architecture", "bev_command_speed", 1, "laptop", "0.001", 1.2),
        ("architecture", "cil_baseline", 0, "laptop", "0.001", 2.0),
        ("architecture", "bev_command_speed", 0, "laptop", "0.0003", 3.0),
        ("architecture", "bev_command_speed", 0, "smoke", "0.001", 7.0),
        ("pseudo_labeling", "bev_planner", 0, "smoke", "0.001", 5.0)]


def _log_runs(uri, tmp, runs=RUNS):
    scenes = tmp / "scenes.json"
    scenes.write_text(json.dumps(SCENES))
    for table in dict.fromkeys(r[0] for r in runs):
        tracker = Tracker(uri, f"selfd/{table}")
        parent = tracker.start_sweep("sweep")
        for _, row, seed, profile, lr, ade in (r for r in runs if r[0] == table):
            params = {"seed": seed, "train": {"lr": lr}, "profile": {"name": profile}}
            tags = {"table": table, "row": row, "seed": seed, "profile": profile, "data": "synthetic",
                    "cell_key": f"{row}-{seed}-{profile}-{lr}"}
            with tracker.cell(parent, f"{row}/seed{seed}", params, tags) as cell:
                cell.log_metrics({"nuscenes_singapore/all/ade": ade, "nuscenes_singapore/night/ade": None})
                if seed == 1:
                    cell.log_artifact(scenes)
        tracker.end_sweep(parent)


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    root, uri = tables_root(tmp_path_factory, "exports", TABLES)
    _log_runs(uri, root)
    return uri, root


def test_run_table_has_digest_and_scenes(db):
    runs = load_runs(db[0], "architecture")
    assert len(runs) == 5 and runs["end_time"].ge(runs["start_time"]).all()
    assert runs.loc[runs["tags.seed"] == "1", "scenes"].tolist() == [SCENES]
    assert runs.loc[runs["tags.seed"] == "0", "scenes"].isna().all()
    laptop = runs[runs["tags.profile"] == "laptop"]
    digests = dict(zip(laptop["params.train.lr"] + "/" + laptop["tags.row"], laptop["config_digest"]))
    assert len(set(laptop["config_digest"])) == 2  # the seed is not part of the config, the lr is
    assert digests["0.001/cil_baseline"] == digests["0.001/bev_command_speed"] != digests["0.0003/bev_command_speed"]


def test_export_is_idempotent_and_merges(db, tmp_path):
    uri, out = db[0], tmp_path / "runs"
    written = export_runs(uri, out, "laptop")
    assert [(p.relative_to(out).as_posix(), n) for p, n in written] == [("laptop/architecture", 4)]
    folder = out / "laptop" / "architecture"
    records = read_export(folder)
    assert sorted(p.stem for p in folder.iterdir()) == sorted(r["run_id"] for r in records)  # a file per run
    assert [r["start_time"] for r in records] == sorted(r["start_time"] for r in records)
    assert {r["tags"]["profile"] for r in records} == {"laptop"}  # smoke only when asked
    assert all("nuscenes_singapore/night/ade" not in r["metrics"] and len(r["config_digest"]) == 12
               for r in records)
    first = {p.name: p.stat().st_mtime_ns for p in folder.iterdir()}
    assert export_runs(uri, out, "laptop") == []  # a rerun changes nothing, touches no file
    assert {p.name: p.stat().st_mtime_ns for p in folder.iterdir()} == first
    shared = dict(records[0], run_id="from-elsewhere", start_time=records[-1]["start_time"] + 1)
    write_export(folder / "from-elsewhere.json", [shared])
    assert export_runs(uri, out, "laptop") == []
    assert [r["run_id"] for r in read_export(folder)][-1] == "from-elsewhere"  # a run only in the folder stays
    assert [p.parent.name for p, _ in export_runs(uri, out, "smoke")] == ["smoke", "smoke"]
    with pytest.raises(SelfdError, match="tables=harsh: no such experiment at .*; known: architecture, pseudo"):
        export_runs(uri, out, "laptop", ["harsh", "architecture"])


def test_an_older_jsonl_export_is_read_and_moved_into_run_files(db, tmp_path):
    uri, out = db[0], tmp_path / "runs"
    export_runs(uri, out, "laptop")
    records = read_exports(out, "architecture")
    legacy = out / "laptop" / "architecture.jsonl"
    shutil.rmtree(out / "laptop" / "architecture")
    write_export(legacy, records + [dict(records[0], run_id="only-in-the-old-file", start_time=records[-1]["start_time"] + 1)])
    assert [r["run_id"] for r in read_exports(out, "architecture")][:-1] == [r["run_id"] for r in records]
    assert export_runs(uri, out, "laptop") == [(out / "laptop" / "architecture", 5)]
    assert not legacy.exists() and len(list((out / "laptop" / "architecture").glob("*.json"))) == 5
    assert read_exports(out, "architecture_other") == []
    with pytest.raises(SelfdError, match="run_id '../x' cannot name a file"):
        write_runs(out, [dict(records[0], run_id="../x")])


def test_report_from_exports_without_the_database(db, tmp_path):
    export_runs(db[0], tmp_path / "reports" / "runs", "laptop")
    absent = f"sqlite:///{tmp_path}/absent.db"
    build_report(absent, tmp_path / "reports", db[1] / "tables", layouts=LAYOUTS, claims=[])
    md = (tmp_path / "reports" / "architecture.md").read_text()
    assert "| bev_command_speed " in md and "1.10 ± 0.14" in md and "runs 4" in md
    assert not (tmp_path / "absent.db").exists()
    assert "No runs yet" in (tmp_path / "reports" / "pseudo_labeling.md").read_text()  # no file before


def test_variant_is_its_own_row_never_averaged(db, tmp_path):
    build_report(db[0], tmp_path, db[1] / "tables", layouts=LAYOUTS, claims=[])
    md = (tmp_path / "architecture.md").read_text()
    rows = [line.split("|")[1].strip() for line in md.splitlines() if line.startswith("| ")][1:]
    ours = [r for r in rows if r.startswith(("cil", "bev_command_speed"))]
    assert ours == ["cil_baseline", "bev_command_speed", "bev_command_speed (train.lr=0.0003)"]
    assert "1.10 ± 0.14" in md and "3.00 (" in md     # 1.0 and 1.2 only; the lr=3e-4 run alone
    assert "Variant bev_command_speed (train.lr=0.0003): 1 run(s)" in md
    assert "7.00" not in md                                    # the smoke run: another profile


def test_other_profiles_never_overwrite_the_committed_report(db, tmp_path):
    """A committed laptop pseudo_labeling table and a database with only smoke runs of it."""
    uri, tables, out = db[0], db[1] / "tables", tmp_path / "reports"
    committed = {"pseudo_labeling.md": "laptop table\n", "pseudo_labeling.tex": "% laptop\n",
                 "whatif.png": "png", "index.md": "- [Table 2: Pseudo]( laptop line\n- Table 2: claim **holds**\n"}
    for name, text in committed.items():
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_text(text)
    assert build_report(uri, out, tables, layouts=LAYOUTS[1:], claims=[]) == []
    assert {p.name: p.read_text() for p in out.iterdir()} == committed  # byte-identical, nothing new
    build_report(uri, out, tables, layouts=LAYOUTS, claims=[])    # Table 1 has laptop runs
    assert all((out / n).read_text() == t for n, t in committed.items() if n != "index.md")
    index = (out / "index.md").read_text()
    assert "- [Table 2: Pseudo]( laptop line" in index and "- Table 2: claim **holds**" in index
    assert "Kept from an earlier build" in index and "(architecture.md)" in index
    build_report(uri, out, tables, layouts=LAYOUTS, claims=[], profile="smoke")
    assert "7.00" in (out / "smoke" / "architecture.md").read_text()
    assert "5.00" in (out / "smoke" / "pseudo_labeling.md").read_text()
    assert (out / "pseudo_labeling.md").read_text() == "laptop table\n"
    build_report(uri, out, tables, layouts=LAYOUTS, claims=[])
    assert (out / "index.md").read_text().endswith("## Other profiles\n\n- [smoke](smoke/index.md)\n")


def test_default_profile_is_the_sweeps():
    conf = yaml.safe_load((TABLE_DIR.parent / "config.yaml").read_text())
    assert {"profile": DEFAULT_PROFILE} in conf["defaults"]


def test_stale_figure_removed_only_with_its_row(db, tmp_path_factory, tmp_path):
    for folder in (tmp_path, tmp_path / "smoke"):
        folder.mkdir(exist_ok=True)
        (folder / "whatif.png").write_text("old")
    build_report(db[0], tmp_path, db[1] / "tables", layouts=LAYOUTS, claims=[])
    assert (tmp_path / "whatif.png").exists()          # no laptop runs of Table 2: not regenerated
    build_report(db[0], tmp_path, db[1] / "tables", layouts=LAYOUTS, claims=[], profile="smoke")
    assert (tmp_path / "smoke" / "whatif.png").exists()  # Table 2's runs, but none of the figure's row
    row = BY_NAME["pseudo_labeling"].figure.row
    root, uri = tables_root(tmp_path_factory, "figure_row", TABLES)
    _log_runs(uri, root, RUNS + [("pseudo_labeling", row, 0, "smoke", "0.001", 6.0)])
    build_report(uri, tmp_path, root / "tables", layouts=LAYOUTS, claims=[], profile="smoke")
    assert not (tmp_path / "smoke" / "whatif.png").exists()  # regenerated from its row's runs, without one


@pytest.mark.parametrize("cli", [report_cli.command, export_cli.command])
def test_out_is_a_file_gives_one_line(cli, tmp_path, monkeypatch, capsys):
    (tmp_path / "file").write_text("x")
    monkeypatch.setattr(sys, "argv", ["x", f"out={tmp_path}/file", f"tracking_uri=sqlite:///{tmp_path}/a.db"])
    with pytest.raises(SystemExit) as exit_:
        run(cli)
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and err.count("\n") == 1 and err.startswith("error: out=") and "is a file" in err
    assert not (tmp_path / "a.db").exists()


def test_bad_export_line_names_file_and_line(tmp_path):
    path = tmp_path / "laptop" / "architecture.jsonl"
    path.parent.mkdir()
    path.write_text('{"run_id": "a", "tags": {}, "params": {}, "metrics": {}}\n{"run_id": 3}\n')
    with pytest.raises(SelfdError, match=r"architecture.jsonl:2: run record without run_id, tags"):
        read_export(path)


def test_scenes_repeated_under_a_subset_are_written_once_and_read_back_whole(tmp_path):
    a, b = {"ade": 1.25, "n": 8}, {"ade": 0.5, "n": 8}
    scenes = {"waymo": {"all": {"s0": a, "s1": b}, "night": {"s1": b}, "rain": {"s0": {"ade": 2.0, "n": 4}}}}
    record = {"run_id": "r", "tags": {}, "params": {}, "metrics": {}, "scenes": scenes}
    path = tmp_path / "t.jsonl"
    write_export(path, [record])
    assert json.loads(path.read_text())["scenes"]["waymo"]["night"] == {"s1": None}  # same as under all
    assert read_export(path) == [record]
    path.write_text('{"run_id": "r", "tags": {}, "params": {}, "metrics": {}, "scenes": {"waymo": {"night": {"s1": null}}}}\n')
    with pytest.raises(SelfdError, match=r"t.jsonl:1: malformed scenes"):
        read_export(path)


def _fake_runs(lrs: list[str], row: str = "hours_low"):
    return pd.DataFrame({"run_id": [f"r{i}" for i in range(len(lrs))], "start_time": range(len(lrs)),
                         "tags.profile": "laptop", "tags.data": "synthetic", "tags.row": row, "tags.hours": "5",
                         "tags.seed": [str(i) for i in range(len(lrs))], "params.train.lr": lrs,
                         "params.seed": [str(i) for i in range(len(lrs))], "metrics.waymo/all/ade": 1.0})


def test_variants_without_named_rows_are_left_out_with_a_note():
    runs, notes = resolve_variants(_fake_runs(["0.001", "0.001", "0.0003"]), BY_NAME["hours"])
    assert list(runs["run_id"]) == ["r0", "r1"]
    assert notes == ["Left out: 1 run(s) of hours_low with another config than the row's (train.lr=0.0003)."]


def test_the_row_is_the_config_with_most_runs_the_latest_on_a_tie():
    runs, _ = resolve_variants(_fake_runs(["0.001", "0.0003"], "bev"), BY_NAME["architecture"])
    assert list(runs["report_row"]) == ["bev (train.lr=0.001)", "bev"]
    assert config_diff({"a": "1", "seed": "0"}, {"a": "1", "b": "2", "seed": "1"}) == "b=(unset)"


def test_the_row_is_the_tables_own_config_when_the_sweep_tagged_it():
    """`rows=[bev] train.lr=3e-4` after the table's own run: the override is the variant, even
    though it is the latest run (the sweep tags it reference=false)."""
    runs = _fake_runs(["0.001", "0.0003"], "bev").assign(**{"tags.reference": ["true", "false"]})
    runs, notes = resolve_variants(runs, BY_NAME["architecture"])
    assert list(runs["report_row"]) == ["bev", "bev (train.lr=0.0003)"]
    assert notes[0].startswith("Variant bev (train.lr=0.0003): 1 run(s)")


def test_a_key_the_code_added_later_is_no_variant():
    """Seed 0 logged again after the config gained an option (closed_loop.record): one cell, the latest;
    a changed value of a key both runs have is still a variant."""
    runs = _fake_runs(["0.001", "0.001", "0.001"], "bev").assign(**{"tags.seed": ["0", "1", "0"]})
    runs["params.seed"] = runs["tags.seed"]
    runs["params.closed_loop.record"] = [None, None, "1"]
    shown, notes = resolve_variants(runs, BY_NAME["architecture"])
    assert sorted(shown["run_id"]) == ["r1", "r2"] and set(shown["report_row"]) == {"bev"} and notes == []
    runs["params.train.lr"] = ["0.001", "0.001", "0.0003"]
    shown, notes = resolve_variants(runs, BY_NAME["architecture"])
    assert sorted(shown["report_row"]) == ["bev", "bev", "bev (train.lr=0.0003)"]


def test_a_config_key_no_stage_reads_is_no_variant():
    """Seed 0 logged again after a profile default its stages never read changed: the same stage
    keys, so one cell (the latest); another stage key is a variant, as is a run without stage tags."""
    runs = _fake_runs(["0.001", "0.001", "0.001"], "bev").assign(**{"tags.seed": ["0", "1", "0"]})
    runs["params.seed"] = runs["tags.seed"]
    runs["params.closed_loop.record"] = ["0", "0", "1"]
    runs["tags.stage.train"] = ["k0", "k1", "k0"]
    shown, notes = resolve_variants(runs, BY_NAME["architecture"])
    assert sorted(shown["run_id"]) == ["r1", "r2"] and set(shown["report_row"]) == {"bev"} and notes == []
    runs["params.closed_loop.record"] = ["0", "1", "1"]  # seed 1 only under the new default: still one row
    shown, notes = resolve_variants(runs, BY_NAME["architecture"])
    assert sorted(shown["run_id"]) == ["r1", "r2"] and set(shown["report_row"]) == {"bev"} and notes == []
    runs["params.closed_loop.record"] = ["0", "0", "1"]
    for train in (["k0", "k1", "k2"], ["k0", "k1", None]):
        shown, notes = resolve_variants(runs.assign(**{"tags.stage.train": train}), BY_NAME["architecture"])
        assert sorted(shown["report_row"]) == ["bev", "bev", "bev (closed_loop.record=1)"], train


def test_the_committed_reports_survive_a_smoke_run(db, tmp_path):
    """`make report` on a fresh clone after a smoke sweep: the committed reports/ byte-identical."""
    out = tmp_path / "reports"
    shutil.copytree(TABLE_DIR.parents[1] / "reports", out, ignore=shutil.ignore_patterns("runs"))
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    export_runs(db[0], out / "runs", "smoke")
    assert build_report(f"sqlite:///{tmp_path}/absent.db", out) == []
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and "runs" not in p.parts} == before
