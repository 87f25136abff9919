"""Table 5 (closed_loop) at the smoke profile through stages, cache, MLflow and the report; and
its graph: one teacher, Town 2 frames only unlabelled or at evaluation, the suite's camera."""
from __future__ import annotations

import json

import cv2
import pytest
from test_sweep import SMOKE, count, runs, sweep

from selfd.errors import SelfdError
from selfd.evaluate.controller import PIDGains
from selfd.evaluate.suites import NOCRASH_REGULAR
from selfd.report.build import build_report
from selfd.report.layouts import BY_NAME
from selfd.report.table_conf import declared_columns, load_table_conf
from selfd.stages import Cache
from selfd.stages.closed_loop import episode_config
from selfd.stages.prepare import open_store
from selfd.stages.train import planner_config
from selfd.sweep.cells import expand

TABLE = ["+table=closed_loop", *SMOKE]


@pytest.fixture(scope="module")
def table_sweep(module_sweeps):
    """The table swept once into its own cache and database: (SweepResult, root)."""
    (result,), root = module_sweeps("closed_loop_table", [TABLE])
    return result, root


def test_rows_share_one_teacher_and_train_on_town1_only():
    cells = {c.row: c for c in expand(TABLE)}
    assert list(cells) == ["cil_baseline", "bev_planner", "selfd_town1", "selfd_town1_2", "oracle_target", "expert"]
    expert = cells.pop("expert").plan  # the upper bound: the world's expert drives, nothing trains
    assert list(expert.nodes) == ["closed_loop.town2"] and expert.metrics["town2"] == [expert.nodes["closed_loop.town2"]]
    drive = expert.nodes["closed_loop.town2"]
    assert not drive.inputs and drive.config["policy"] == "expert" and drive.config["size"] == [48, 32]
    assert "policy" not in cells["bev_planner"].plan.nodes["closed_loop.town2"].config  # planners keep their keys
    oracle = cells.pop("oracle_target").plan.nodes  # the ceiling: Town 2's own labelled split
    assert oracle["train"].inputs["data"] == oracle["suite.town2.train"].ref
    assert oracle["suite.town2.train"].config["towns"] == ["town2"] and oracle["suite.town2.train"].config["labelled"]
    teacher = cells["bev_planner"].plan.nodes["train"]
    for row in ("selfd_town1", "selfd_town1_2"):
        nodes = cells[row].plan.nodes
        assert nodes["teacher"] == teacher and nodes["label.1"].config["labeler"]["name"] == "whatif_uniform"
        assert nodes["evaluate.town2"].inputs["checkpoint"] == nodes["finetune.1"].ref
    towns = {row: cells[row].plan.nodes[f"suite.{t}.unlabelled"].config["towns"]
             for row, t in (("selfd_town1", "town1"), ("selfd_town1_2", "town1_town2"))}
    assert towns == {"selfd_town1": ["town1"], "selfd_town1_2": ["town1", "town2"]}
    for cell in cells.values():
        nodes = cell.plan.nodes
        learning = [n for n in nodes.values() if n.stage in ("train", "label")]
        read = {ref for n in learning for ref in n.inputs.values()} - {n.ref for n in learning}
        assert nodes["suite.town2.val"].ref not in read, cell.row
        train = nodes["suite.town1.train"].config
        assert train["labelled"] and train["weathers"] is None  # suite_samples: the train weathers only
        assert cell.plan.metrics["town2"] == [nodes["evaluate.town2"], nodes["closed_loop.town2"]]
    cil = cells["cil_baseline"].plan.nodes["train"].config["planner"]
    # the bev planners carry the suite's camera only for the image-point loss (issue 13)
    assert cil["camera"] == teacher.config["planner"]["camera"] == "nocrash_regular"
    assert teacher.config["loss"]["lambda_points"] == 20.0
    assert cells["bev_planner"].plan.nodes["suite.town1.train"].config["labels"] == "centre"
    assert "labels" not in cells["bev_planner"].plan.nodes["suite.town2.val"].config  # clean, driven
    assert planner_config(cil).camera == NOCRASH_REGULAR.camera(48, 32)


def test_every_cell_has_its_numbers_and_artefacts(table_sweep):
    result, root = table_sweep
    assert not result.failed and len(result.logged) == 6
    conf = load_table_conf("closed_loop")
    columns = declared_columns(conf, BY_NAME["closed_loop"])
    assert {m for _, _, m in columns} == {"ade", "fde", "sr", "rc", "coll_per_10km", "collision", "off_route",
                                          "timeout", "stuck"}
    from mlflow.tracking import MlflowClient
    client = MlflowClient(f"sqlite:///{root / 'mlflow.db'}")
    children = runs(root, "closed_loop")[1]
    assert sorted(r.data.tags["row"] for r in children) == sorted(conf["rows"])
    for run in children:
        metrics = run.data.metrics
        assert run.info.status == "FINISHED"
        expert = run.data.tags["row"] == "expert"  # drives only: no open-loop ADE
        for target, subset, metric in columns:
            # the smoke profile drives day_clear only; a situation the one episode never met has no stopping share
            if subset != "dusk_rain" and not metric.startswith("stopped_") and not (expert and metric in ("ade", "fde")):
                assert metrics[f"{target}/{subset}/{metric}"] >= 0, (run.info.run_name, metric)
        assert metrics["town2/day_clear/episodes"] == 1 and (expert or metrics["town2/all/n"] == 8)
        assert sum(metrics[f"town2/all/failed_{s}"] for s in ("junction", "lead", "straight")) == \
            1 - metrics["town2/all/success"]
        assert sum(metrics[f"town2/all/{o}"] for o in ("success", "collision", "timeout", "off_route", "stuck")) == 1
        names = {a.path for a in client.list_artifacts(run.info.run_id)}
        kind = "success" if metrics["town2/all/success"] else "failure"  # the one episode is recorded
        assert {"records.json", f"{kind}_town2_r00_day_clear.mp4", f"{kind}_town2_r00_day_clear_topdown.png",
                "scenes.json", "failures.json"} <= names, names
        assert ("failures.png" in names) == (kind == "failure")

    cache = Cache(root / "cache")
    cell = next(c for c in expand(TABLE) if c.row == "selfd_town1_2")
    drive = cache.path(cell.plan.nodes["closed_loop.town2"].ref)
    episode = json.loads((drive / "episodes.json").read_text())[0]
    video = cv2.VideoCapture(str(drive / episode["video"]))
    assert int(video.get(cv2.CAP_PROP_FRAME_COUNT)) == episode["steps"]  # one frame per policy call
    assert (drive / episode["topdown"]).read_bytes()[:4] == b"\x89PNG"
    scenes = json.loads((drive / "scenes.json").read_text())  # per route: the claims' bootstrap unit
    assert scenes["all"]["town2-r00"]["n"] == 1 and set(scenes) == {"all", "day_clear"}
    train = open_store(cache.path(cell.plan.nodes["suite.town1.train"].ref))
    assert cell.plan.nodes["suite.town1.train"].config["recovery"] == 0.5 and train.labelled.all()
    assert "recovery" not in cell.plan.nodes["suite.town2.val"].config  # open-loop val stays clean
    union = open_store(cache.path(cell.plan.nodes["suite.town1_town2.unlabelled"].ref))
    assert union.index["dataset"].value_counts().to_dict() == {"nocrash_regular_town1": 16,
                                                               "nocrash_regular_town2": 16}
    assert not union.labelled.any()


def test_rerun_computes_nothing_and_the_report_shows_the_table(table_sweep, tmp_path, monkeypatch):
    _, root = table_sweep
    monkeypatch.chdir(root)
    cache = Cache(root / "cache")
    before = len(cache.events())
    again = sweep(TABLE)
    assert again.skipped == 6 and not again.logged and again.counts.stages == 0
    assert not [e for e in cache.events()[before:] if e["event"] in ("started", "computed")]
    assert count(cache, "computed", "train") == 7  # cil, the teacher, two pre-trained and fine-tuned students, oracle
    build_report(f"sqlite:///{root / 'mlflow.db'}", tmp_path, profile="smoke")
    table = (tmp_path / "smoke" / "closed_loop.md").read_text()
    assert "runs 6" in table and "selfd_town1_2" in table and "No runs yet" not in table
    assert "Town 2 day_clear SR %" in table and "stopped" in table
    assert "## Recorded episodes" in table
    folder = tmp_path / "smoke" / "closed_loop"
    for row in ("cil_baseline", "bev_planner", "selfd_town1", "selfd_town1_2"):  # one episode each: its kind
        kinds = [k for k in ("success", "failure") if (folder / f"{row}_{k}.mp4").is_file()]
        assert len(kinds) == 1 and (folder / f"{row}_{kinds[0]}_topdown.png").is_file(), row
        assert f"](closed_loop/{row}_{kinds[0]}.mp4)" in table and f"](closed_loop/{row}_{kinds[0]}_topdown.png)" in table
    assert "### Where episodes fail" in table and "hit the roadside" in table and "standing % behind a lead" in table
    assert "### Ceilings" in table and "oracle_target: headroom" in table and "on SR %" in table
    failed = [row for row in ("cil_baseline", "bev_planner") if (folder / f"{row}_failure.mp4").is_file()]
    for row in failed:  # a failed episode: its kind's strip, linked
        assert (folder / f"{row}_failures.png").read_bytes()[:4] == b"\x89PNG" and f"](closed_loop/{row}_failures.png)" in table
    index = (tmp_path / "index.md") if (tmp_path / "index.md").is_file() else tmp_path / "smoke" / "index.md"
    assert "SelfD (Town 1) drives better than the BEV planner" in index.read_text()


def test_episode_config_from_plain_data():
    cfg = episode_config({"max_stopped_s": 5.0, "traffic": {"cruise": 8.0},
                          "controller": {"speed_pid": {"kp": 1.0, "ki": 0.1}, "aim": [0.4, 0.7, 0.4]}})
    assert (cfg.max_stopped_s, cfg.traffic.cruise, cfg.controller.aim) == (5.0, 8.0, (0.4, 0.7, 0.4))
    assert cfg.controller.speed_pid == PIDGains(1.0, 0.1) and cfg.timeout_speed == 2.0  # NoCrash's default
    with pytest.raises(SelfdError, match="closed_loop episode config: .*timeout_sped"):
        episode_config({"timeout_sped": 1.0})
