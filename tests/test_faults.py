"""Faults through `python -m selfd.sweep` (its main(), in process): every one a single last line,
and a sweep's start ends the RUNNING runs that a killed sweep left behind."""
from __future__ import annotations

import os
import sys

import pytest
from test_sweep import SMOKE, runs
from test_tracking import dead_pid

from selfd.cli import sweep as sweep_cli
from selfd.sweep.cells import expand
from selfd.tracking import Tracker
from selfd.tracking.tracker import PID_TAG, TrackingError

ONE_CELL = ["+table=architecture", *SMOKE, "rows=[bev_none]", "targets=[nuscenes_singapore]"]


def sweep_lines(run_cli, args: list[str]) -> tuple[int, list[str], str]:
    """(exit status, stderr's non-empty lines, stdout) of the sweep command line."""
    code, out, err = run_cli(sweep_cli.main, *args)
    return code, [ln for ln in err.replace("\r", "\n").splitlines() if ln.strip()], out


@pytest.mark.parametrize("args, message", [
    (["seeds=abc"], "error: seeds=abc: must be a positive integer (seeds per cell)"),
    (["seeds=0"], "error: seeds=0: must be a positive integer (seeds per cell)"),
    (["seed=-1"], "error: seed=-1: must be a non-negative integer (the first seed)"),
    (["train.lr=abc"], "error: train.lr='abc': expected a number (TrainConfig.lr)"),
    (["train.epochs=1.5"], "error: train.epochs=1.5: expected an integer (TrainConfig.epochs)"),
    (["train.augment.enabled=maybe"], "error: train.augment.enabled='maybe': expected true or false "
                                      "(AugmentConfig.enabled)"),
    (["profile.image_size=[48,x]"], "error: profile.image_size=[48, 'x']: expected a list of integers >= 32 "
                                    "(ProfileOptions.image_size)"),
    # the groups no stage dataclass types: their declared types, ranges and choices (selfd/sweep/schema.py)
    (["data.seed=abc"], "error: data.seed='abc': expected an integer >= 0 (DataOptions.seed)"),
    (["labeler.queries=many"], "error: labeler.queries='many': expected an integer >= 1 (LabelerOptions.queries)"),
    (["labeler.name=oracle"], "error: labeler.name='oracle': expected one of no_whatif, truth, vo, "
                              "whatif_prior, whatif_uniform (LabelerOptions.name)"),
    (["runtime.threads=two"], "error: runtime.threads='two': expected an integer >= 1 or null (RuntimeOptions.threads)"),
    (["runtime.device=tpu"], "error: runtime.device='tpu': expected one of auto, cpu, cuda (RuntimeOptions.device)"),
    (["executor=processes", "executor.workers=-1"], "error: executor.workers=-1: expected an integer >= 1 "
                                                    "(ExecutorOptions.workers)"),
    (["profile.closed_loop.routes=x"], "error: profile.closed_loop.routes='x': expected an integer >= 1 "
                                       "(ClosedLoopScale.routes)"),
    (["profile.closed_loop.episode.timeout_speed=fast"], "error: profile.closed_loop.episode.timeout_speed='fast': "
                                                         "expected a number (ClosedLoopConfig.timeout_speed)"),
    (["profile.lr_schedule=linear"], "error: profile.lr_schedule='linear': expected one of constant, cosine "
                                     "(ProfileOptions.lr_schedule)"),
    (["profile.samples.train=0"], "error: profile.samples={'train': 0, 'val': 8}: expected a mapping of names to "
                                  "integers >= 1 or null (ProfileOptions.samples)"),
    (["selfd.iterations=0"], "error: selfd.iterations=0: expected an integer >= 1 (SelfdOptions.iterations)"),
])
def test_bad_counts_and_typed_options_are_one_line_before_mlflow(args, message, tmp_path, monkeypatch, run_cli):
    monkeypatch.chdir(tmp_path)
    code, err, _ = sweep_lines(run_cli, [*ONE_CELL, *args])
    assert (code, err) == (2, [message])
    assert not [p.name for p in tmp_path.iterdir()]  # no cache, mlflow.db or Hydra outputs/


def test_garbage_database_is_one_line_naming_it(tmp_path, monkeypatch, run_cli):
    monkeypatch.chdir(tmp_path)
    garbage = os.urandom(4096)
    (tmp_path / "mlflow.db").write_bytes(garbage)
    code, err, _ = sweep_lines(run_cli, ONE_CELL)
    assert (code, err) == (2, [f"error: {tmp_path / 'mlflow.db'}: not an MLflow/SQLite database"])
    assert (tmp_path / "mlflow.db").read_bytes() == garbage and not (tmp_path / "cache").exists()


@pytest.mark.parametrize("fault, code, last", [
    (TrackingError("mlflow.db: MLflow tracking store failed: disk I/O error"), 2,
     "error: mlflow.db: MLflow tracking store failed: disk I/O error"),
    (KeyboardInterrupt(), 130, "interrupted"),
])
def test_fault_mid_sweep_is_the_last_line_after_the_progress_bar(fault, code, last, tmp_path, monkeypatch, run_cli):
    monkeypatch.chdir(tmp_path)

    def first_stage_done(*args):
        raise fault
    monkeypatch.setattr("selfd.sweep.cell_log.CellLogger.__call__", first_stage_done)
    status, err, _ = sweep_lines(run_cli, ONE_CELL)
    assert status == code and err[-1] == last and len([ln for ln in err if ln == last]) == 1
    assert all(ln.startswith("sweep architecture:") for ln in err[:-1]) and err[:-1]  # only bar redraws
    assert "Traceback" not in "\n".join(err)
    parents, _ = runs(tmp_path, "architecture")
    assert [r.info.status for r in parents] == ["KILLED" if code == 130 else "FAILED"]


def test_sweep_start_ends_runs_of_a_dead_sweep(tmp_path, monkeypatch, run_cli):
    """A SIGKILLed sweep, simulated: its parent and child RUNNING with the pid of a process gone.
    The next sweep (whose one cell is FINISHED already, so it computes nothing) ends them."""
    monkeypatch.chdir(tmp_path)
    (cell,) = expand(ONE_CELL)
    tracker = Tracker(f"sqlite:///{tmp_path / 'mlflow.db'}", "selfd/architecture")
    parent = tracker.start_sweep("done")
    with tracker.cell(parent, cell.run_name, {}, {"cell_key": cell.key}):
        pass
    tracker.end_sweep(parent)
    gone = {PID_TAG: dead_pid()}
    killed = tracker.start_sweep("killed", gone)
    tracker.client.create_run(tracker.experiment_id, run_name="bev_none/seed0",
                              tags={"mlflow.parentRunId": killed, "cell_key": cell.key} | gone)
    code, err, out = sweep_lines(run_cli, ONE_CELL)
    assert code == 0, err
    assert "0 logged FINISHED, 1 skipped" in out and "2 RUNNING runs of dead sweep processes marked KILLED" in out
    parents, children = runs(tmp_path, "architecture")
    assert sorted(r.info.status for r in parents + children) == ["FINISHED", "FINISHED", "KILLED", "KILLED"]
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").rglob("manifest.json"))
