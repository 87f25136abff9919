"""A table is one spec: conf/table/<name>.yaml (rows, columns, its `report` block) read into a
TableSpec, plus the claims registered for it. A new table is one YAML file (and, if it has
any, its claims): the report renders it with no code change. Every committed table's spec is
complete, and the sweep composes the same file without the report block reaching a stage."""
from __future__ import annotations

import json
import shutil

import pytest

from selfd.errors import SelfdError
from selfd.report import claims as claims_module
from selfd.report.build import build_report
from selfd.report.claims import HOLDS, TABLE_CLAIMS, better, claims, registered_claims
from selfd.report.paper import load_paper
from selfd.report.table_conf import TABLE_DIR, Figure, load_spec, load_specs, spec_problems, table_spec

TOY = """# A table the project does not have: two rows on Waymo, no paper numbers.
name: toy
title: Toy Table
cell: supervised
rows: {base: [], better: [model=cil]}
columns: [{target: waymo, subset: all}]
metrics: [ade]
report: {label: Table 99, order: 9, note: "A toy column means nothing."}
"""
TOY_HOURS = """name: toy_hours
title: Toy Hours
rows: {low: [], high: []}
columns: [{target: waymo, subset: all}]
metrics: [ade]
report:
  label: Figure 99
  order: 10
  paper: hours_scaling
  row_field: hours
  figure: {kind: hours_curve, file: toy_hours.png, link: toy curve}
"""
BARE = """name: bare
rows: {only: []}
columns: [{target: waymo, subset: all}]
metrics: [ade]
"""
# (row, seed, Waymo ADE, hours tag): "better" clearly beats "base" on every seed
RUNS = {"toy": [("base", s, 2.0 + 0.05 * s, None) for s in range(3)]
        + [("better", s, 1.0 + 0.05 * s, None) for s in range(3)],
        "toy_hours": [(row, s, ade + 0.1 * s, h) for row, h, ade in (("low", 1.0, 2.0), ("high", 10.0, 1.0))
                      for s in range(2)]}


def _record(table: str, row: str, seed: int, ade: float, hours) -> dict:
    """One FINISHED run as `selfd-export` writes it (the older layout, reports/runs/<profile>/<table>.jsonl)."""
    tags = {"table": table, "row": row, "seed": str(seed), "profile": "laptop", "data": "synthetic",
            "cell_key": f"{table}-{row}-{seed}"} | ({"hours": str(hours)} if hours is not None else {})
    return {"run_id": f"{table}-{row}-{seed}", "run_name": f"{row}/seed{seed}", "parent_run_id": "p",
            "start_time": seed, "end_time": seed + 1, "config_digest": f"{table}-{row}", "scenes": None,
            "params": {"seed": str(seed), "profile.backbone": "resnet18"}, "tags": tags,
            "metrics": {"waymo/all/ade": ade}}


@pytest.fixture
def toy_tables(tmp_path):
    """A table folder: the project's tables and three new ones (a table, an hours curve, one with
    no report block); their runs exported under reports/runs."""
    tables = tmp_path / "tables"
    shutil.copytree(TABLE_DIR, tables)
    for name, text in (("toy", TOY), ("toy_hours", TOY_HOURS), ("bare", BARE)):
        (tables / f"{name}.yaml").write_text(text)
    runs = tmp_path / "reports" / "runs" / "laptop"
    runs.mkdir(parents=True)
    for table, rows in RUNS.items():
        (runs / f"{table}.jsonl").write_text("".join(json.dumps(_record(table, *r)) + "\n" for r in rows))
    return tables, tmp_path / "reports", f"sqlite:///{tmp_path}/absent.db"


def test_every_committed_table_has_a_complete_spec():
    from selfd.sweep.config import table_names
    specs, paper = load_specs(), load_paper()
    assert [s.name for s in specs][0] == "architecture" and sorted(s.name for s in specs) == sorted(table_names())
    assert [s.order for s in specs] == sorted(s.order for s in specs)
    assert {problem for s in specs for problem in spec_problems(s, paper)} == set()
    assert len({s.label for s in specs}) == len(specs)  # one label per table
    assert set(TABLE_CLAIMS) <= {s.name for s in specs}  # claims only of tables that exist
    by_name = {s.name: s for s in specs}
    assert by_name["hours"].figure == Figure("hours_curve", "hours.png", "curve")
    assert by_name["capacity"].figure == Figure("hours_curve", "capacity.png", "curve", series="backbone")
    assert by_name["harsh_statistics"].columns[:3] == (("", "all", "total_scenes"), ("", "all", "night_scenes"),
                                                       ("", "all", "rainy_scenes"))


def test_a_spec_lacking_its_report_block_is_incomplete():
    spec = table_spec({"rows": {"a": []}, "columns": [{"target": "waymo"}], "metrics": ["ade"]}, "new")
    assert spec.label == "new" and spec.row_field == "row" and spec.columns == (("waymo", "all", "ade"),)
    assert spec_problems(spec, load_paper()) == ["new: no report block"]
    spec = table_spec({"rows": {"a": []}, "report": {"label": "Table 9", "paper": "nope"}}, "new")
    assert spec_problems(spec, load_paper()) == ["new: report.order missing",
                                                 "new: report.paper 'nope' is not a table of paper_tables.yaml",
                                                 "new: no columns x metrics"]


@pytest.mark.parametrize("report, match", [
    ({"lable": "Table 9"}, "report: unknown key 'lable'; known: label, order"),
    ({"row_field": "seed"}, "report.row_field 'seed': expected one of row, target, hours"),
    ({"order": "first"}, "report.order: expected a number"),
    ({"counts": "yes"}, "report.counts: expected true or false"),
    ({"figure": {"kind": "movie", "file": "x.mp4"}}, "report.figure.kind 'movie': expected one of"),
    ({"figure": {"kind": "artifact", "file": "x.png"}}, "an artifact names the row"),
    ({"figure": {"kind": "hours_curve"}}, "report.figure: no file"),
    ({"figure": {"kind": "artifact", "file": "x.png", "row": "a", "size": 3}}, "report.figure: unknown key 'size'"),
])
def test_a_bad_report_block_names_the_file_and_the_key(tmp_path, report, match):
    (tmp_path / "new.yaml").write_text(json.dumps({"name": "new", "rows": {"a": []}, "report": report}))
    with pytest.raises(SelfdError, match=f"^{tmp_path / 'new.yaml'}: .*{match}"):
        load_spec("new", tmp_path)


def test_the_file_name_is_the_table_name(tmp_path):
    (tmp_path / "new.yaml").write_text("name: old\nrows: {a: []}\n")
    with pytest.raises(SelfdError, match="name 'old' is not the file's name 'new'"):
        load_specs(tmp_path)


def test_a_new_table_is_one_yaml_file_plus_its_claims(toy_tables, monkeypatch):
    tables, out, uri = toy_tables
    monkeypatch.setattr(claims_module, "TABLE_CLAIMS", dict(TABLE_CLAIMS))  # registered for this test only

    @claims("toy", baseline="base")
    def _toy(claim):
        return [claim("The better row beats the base row on Waymo", better("better", "base", target="waymo"))]

    assert [c.table for c in registered_claims(["toy"])] == ["toy"]
    written = {p.name for p in build_report(uri, out, tables)}
    assert {"toy.md", "toy.tex", "toy_hours.md", "toy_hours.png", "bare.md", "index.md"} <= written
    md = (out / "toy.md").read_text()
    assert md.startswith("# Table 99: Toy Table\n") and "`python -m selfd.sweep +table=toy`" in md
    assert "> **Note.** A toy column means nothing." in md  # the table's own note
    assert "| base " in md and "2.05 ± 0.05 (–)" in md and "**1.05 ± 0.05** (–)" in md
    assert md.index("| base ") < md.index("| better ")  # the file's row order
    assert r"\caption{Toy Table. Ours: mean $\pm$ std over seeds" in (out / "toy.tex").read_text()
    curve = (out / "toy_hours.md").read_text()
    assert "![Toy Hours](toy_hours.png)" in curve and curve.index("| 1 h ") < curve.index("| 10 h ")
    assert (out / "toy_hours.png").read_bytes()[:4] == b"\x89PNG"
    index = (out / "index.md").read_text().splitlines()
    lines = [line for line in index if line.startswith("- [")]
    assert lines[-3:] == [
        "- [Table 99: Toy Table](toy.md) ([LaTeX](toy.tex)): 6 runs (profile laptop, data synthetic world 0)",
        "- [Figure 99: Toy Hours](toy_hours.md) ([LaTeX](toy_hours.tex), [toy curve](toy_hours.png)): "
        "4 runs (profile laptop, data synthetic world 0)",
        "- [bare: Bare](bare.md) ([LaTeX](bare.tex)): no runs yet"]  # no report block: after the rest
    assert lines[0].startswith("- [Table 1: Model Architecture](architecture.md)")
    claim = next(line for line in index if line.startswith("- Table 99: The better row"))
    assert f"**{HOLDS}**" in claim and "(laptop, synthetic world 0)" in claim
    assert any(line.startswith("- Table 99: smallest resolvable difference (laptop, synthetic world 0): Waymo ADE")
               for line in index)


def test_claims_register_once_per_table(monkeypatch):
    monkeypatch.setattr(claims_module, "TABLE_CLAIMS", dict(TABLE_CLAIMS))
    with pytest.raises(ValueError, match="claims of table 'harsh' registered twice"):
        claims("harsh")(lambda claim: [])
    assert [c.table for c in registered_claims()][:2] == ["architecture", "architecture"]


def test_the_sweep_composes_the_same_table_and_no_stage_sees_the_report_block():
    """Hydra composes conf/table/<name>.yaml with its report block under `table`; read back as
    a spec it is the report's; `table` is never part of a cell's identity (its params and key)
    and no stage config holds a report block (a cell of each table's first row)."""
    from selfd.sweep.cells import make_cell
    from selfd.sweep.config import Composer
    compose, smoke = Composer(), ["profile=smoke"]
    for spec in load_specs():
        table = compose([f"+table={spec.name}", *smoke])["table"]
        assert "report" in table and table_spec(table, spec.name) == spec
        cell = make_cell(table, spec.rows[0], 0, smoke, compose)
        assert cell.config["table"]["report"] == table["report"] and "table" not in cell.identity
        for node in cell.plan.nodes.values():
            assert '"report"' not in json.dumps(node.config, sort_keys=True, default=str), (spec.name, node.stage)
