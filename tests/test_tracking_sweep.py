"""A real smoke sweep read back with the MLflow client: loss curves with a step per epoch, the
child's real duration, its datasets, its config, the parent's unique name and git tags."""
from __future__ import annotations

import re

import pytest
import yaml

from test_sweep import SMOKE, runs, sweep
from selfd.core.device import cpu_model
from selfd.stages import Cache


@pytest.mark.slow
def test_a_sweep_s_runs_read_back_as_a_user_expects(tmp_path, monkeypatch):
    import mlflow
    monkeypatch.chdir(tmp_path)
    result = sweep(["+table=architecture", "rows=[bev_command_speed]", "profile.epochs=2", *SMOKE])
    assert not result.failed and len(result.logged) == 1
    (parent,), (child,) = runs(tmp_path, "architecture")
    client = mlflow.tracking.MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    run_id = child.info.run_id

    loss = sorted(client.get_metric_history(run_id, "train/loss"), key=lambda m: m.step)
    assert [m.step for m in loss] == [1, 2] and loss[1].value < loss[0].value
    assert {"train/plan_l1", "train/lr", "stage_s/train"} <= set(child.data.metrics)

    cache = Cache(tmp_path / "cache")
    walls = [cache.manifest(n.ref)["wall_s"] for n in result.logged[0][0].plan.nodes.values()]
    seconds = (child.info.end_time - child.info.start_time) / 1000
    assert seconds >= max(walls) and seconds >= 0.9 * sum(walls) - 1  # the stages ran one after another
    assert child.data.tags["stage_cpus"] == cpu_model() != ""  # every stage computed here, on this CPU
    assert child.info.start_time >= parent.info.start_time - 1000

    inputs = {d.dataset.name: {t.key: t.value for t in d.tags}["mlflow.data.context"]
              for d in child.inputs.dataset_inputs}
    assert inputs == {"nuscenes_boston/train": "training", "nuscenes_singapore/val": "evaluation",
                      "nuscenes_boston/val": "evaluation"}

    config = yaml.safe_load(mlflow.artifacts.load_text(f"{child.info.artifact_uri}/config.yaml"))
    assert config["profile"]["epochs"] == 2 and config["table"]["name"] == "architecture"
    assert re.fullmatch(r"sweep \d\d-\d\d \d\d:\d\d:\d\d [0-9a-f]{6}", parent.info.run_name)  # run_sweep's name
    for run in (parent, child):
        assert re.fullmatch(r"[0-9a-f]{40}", run.data.tags["mlflow.source.git.commit"])
        assert run.data.tags["selfd.git_dirty"] in ("true", "false") and "selfd.command" in run.data.tags
