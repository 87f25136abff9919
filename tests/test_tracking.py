"""Tracker on a temporary SQLite database: nesting, statuses, finished cells, parallel workers."""
from __future__ import annotations

import multiprocessing
import os
import random
import re
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass

import pytest

from selfd.errors import SelfdError
from selfd.tracking import Tracker, flatten_params, load_runs
from selfd.tracking.finished import finished_cells
from selfd.tracking.params import MAX_PARAM_VALUE
from selfd.tracking.tracker import HOST_TAG, PID_TAG, PROCESS_TAG, TrackingError

FORK = multiprocessing.get_context("fork")


@pytest.fixture(scope="module")
def uri(tmp_path_factory):
    """One database for the module (creating it costs seconds); each test its own experiment."""
    return f"sqlite:///{tmp_path_factory.mktemp('mlflow')}/mlflow.db"


def _status(tracker: Tracker, run_name: str) -> list[str]:
    """Statuses of the runs named `run_name` (a sweep's name: its parent, named "<name> <time> <id>")."""
    runs = tracker.client.search_runs([tracker.experiment_id], f"attributes.run_name LIKE '{run_name}%'")
    return [r.info.status for r in runs if r.info.run_name == run_name or "mlflow.parentRunId" not in r.data.tags
            and re.fullmatch(re.escape(run_name) + r" \d\d-\d\d \d\d:\d\d:\d\d [0-9a-f]{6}", r.info.run_name)]


def test_round_trip_parent_and_two_children(uri, tmp_path):
    tracker = Tracker(uri, "selfd/round_trip")
    parent = tracker.start_sweep("sweep", {"table": "round_trip"})
    params = {"model": {"kind": "bev_multi", "lr": 0.001}, "targets": ["a", "b"], "long": "x" * 7000}
    artefact = tmp_path / "metrics.json"
    artefact.write_text('{"ade": 1.5}')
    for seed, ade in enumerate([1.5, 2.5]):
        tags = {"table": "round_trip", "row": "bev", "seed": seed, "cell_key": f"key{seed}"}
        with tracker.cell(parent, f"bev/seed{seed}", params, tags) as run:
            run.log_metrics({"nuscenes_singapore/all/ade": ade, "nuscenes_singapore/night/ade": None})
            run.log_artifact(artefact)
    tracker.end_sweep(parent)

    runs = load_runs(uri, "round_trip")
    assert len(runs) == 2 and set(runs["parent_run_id"]) == {parent}
    assert list(runs["metrics.nuscenes_singapore/all/ade"]) == [1.5, 2.5]
    assert runs["metrics.nuscenes_singapore/night/ade"].isna().all()
    assert list(runs["tags.seed"]) == ["0", "1"] and list(runs["tags.row"]) == ["bev", "bev"]
    assert runs["tags.git_commit"].str.len().min() > 0
    assert runs.loc[0, "params.model.lr"] == "0.001" and runs.loc[0, "params.targets"] == '["a", "b"]'
    assert len(runs.loc[0, "params.long"]) == MAX_PARAM_VALUE
    assert _status(tracker, "sweep") == ["FINISHED"]
    art_dir = tracker.client.get_run(runs.loc[0, "run_id"]).info.artifact_uri
    assert os.path.isfile(os.path.join(art_dir.removeprefix("file://"), "metrics.json"))


def test_exception_marks_the_cell_failed(uri):
    tracker = Tracker(uri, "selfd/failing")
    parent = tracker.start_sweep("sweep")
    with pytest.raises(ValueError, match="boom"):
        with tracker.cell(parent, "broken", {"a": 1}, {"cell_key": "k1", "row": "r"}):
            raise ValueError("boom")
    assert _status(tracker, "broken") == ["FAILED"]
    assert not tracker.finished_cell("k1")
    assert load_runs(uri, "failing").empty


def test_keyboard_interrupt_marks_the_cell_killed(uri):
    tracker = Tracker(uri, "selfd/interrupted")
    parent = tracker.start_sweep("sweep")
    with pytest.raises(KeyboardInterrupt):
        with tracker.cell(parent, "stopped", {}, {"cell_key": "k"}):
            raise KeyboardInterrupt
    assert _status(tracker, "stopped") == ["KILLED"]


def test_finished_cell_only_after_success(uri):
    tracker = Tracker(uri, "selfd/finished")
    parent = tracker.start_sweep("sweep")
    with tracker.cell(parent, "ok", {}, {"cell_key": "abc123"}):
        assert not tracker.finished_cell("abc123")  # still RUNNING
    assert tracker.finished_cell("abc123") and not tracker.finished_cell("other")
    assert tracker.finished_cells() == {"abc123"}
    with pytest.raises(SelfdError, match="cell_key"):
        tracker.finished_cell("a'b")


def test_the_store_read_without_mlflow_agrees_with_the_tracker_or_says_nothing(uri, tmp_path):
    tracker = Tracker(uri, "selfd/quick")
    parent = tracker.start_sweep("sweep")
    names = ["selfd/quick", "selfd/never_created"]
    assert finished_cells(uri, names) is None  # the sweep's parent is RUNNING: only the Tracker may end it
    for key in ("k1", "k2"):
        with tracker.cell(parent, key, {}, {"cell_key": key}):
            pass
    with pytest.raises(RuntimeError), tracker.cell(parent, "failed", {}, {"cell_key": "k3"}):
        raise RuntimeError("a failed cell is not finished")
    tracker.end_sweep(parent)
    assert finished_cells(uri, names) == {"selfd/quick": tracker.finished_cells(), "selfd/never_created": set()}
    assert tracker.finished_cells() == {"k1", "k2"}
    tracker.client.delete_run(tracker._search("tags.cell_key = 'k2'")[0].info.run_id)  # deleted in the UI
    assert finished_cells(uri, ["selfd/quick"]) == {"selfd/quick": {"k1"}} == {"selfd/quick": tracker.finished_cells()}
    garbage = tmp_path / "garbage.db"
    garbage.write_text("not a database")
    for other in ("http://localhost:5000", f"sqlite:///{tmp_path}/none.db", f"sqlite:///{garbage}"):
        assert finished_cells(other, names) is None  # left to MLflow, which says what is wrong
    assert not (tmp_path / "none.db").exists()


def _log_one_cell(tracker: Tracker, parent: str, index: int) -> str:
    with tracker.cell(parent, f"worker{index}", {"i": index}, {"cell_key": f"w{index}", "row": "r"}) as run:
        run.log_metrics({"t/all/ade": float(index)})
    return run.run_id


def test_two_worker_processes_log_to_one_database(uri):
    tracker = Tracker(uri, "selfd/parallel")  # database and experiment exist before the workers
    parent = tracker.start_sweep("sweep")
    with FORK.Pool(2) as pool:
        ids = pool.starmap(_log_one_cell, [(tracker, parent, 0), (tracker, parent, 1)])
    tracker.end_sweep(parent)
    runs = load_runs(uri, "parallel")
    assert sorted(runs["run_id"]) == sorted(ids)
    assert sorted(runs["metrics.t/all/ade"]) == [0.0, 1.0]


def _cell_forever(tracker: Tracker, parent: str, name: str, die: bool) -> None:
    with tracker.cell(parent, name, {}, {"cell_key": name}):
        if die:
            os._exit(3)  # a worker that vanishes without cleaning up (like SIGKILL)
        time.sleep(60)


def _wait_running(tracker: Tracker, name: str) -> None:
    for _ in range(200):
        if _status(tracker, name) == ["RUNNING"]:
            return
        time.sleep(0.05)
    raise AssertionError(f"{name} never started")


def test_sigterm_marks_the_cell_killed(uri):
    tracker = Tracker(uri, "selfd/terminated")
    parent = tracker.start_sweep("sweep")
    worker = FORK.Process(target=_cell_forever, args=(tracker, parent, "victim", False))
    worker.start()
    _wait_running(tracker, "victim")
    time.sleep(0.2)  # inside the block, past the param logging
    os.kill(worker.pid, signal.SIGTERM)
    worker.join(20)
    assert worker.exitcode == 128 + signal.SIGTERM
    assert _status(tracker, "victim") == ["KILLED"]


def test_end_sweep_marks_cells_of_dead_workers_killed(uri):
    tracker = Tracker(uri, "selfd/dead_worker")
    parent = tracker.start_sweep("sweep")
    worker = FORK.Process(target=_cell_forever, args=(tracker, parent, "ghost", True))
    worker.start()
    worker.join(20)
    assert _status(tracker, "ghost") == ["RUNNING"]
    tracker.end_sweep(parent, "FAILED")
    assert _status(tracker, "ghost") == ["KILLED"] and _status(tracker, "sweep") == ["FAILED"]
    with pytest.raises(SelfdError, match="status"):
        tracker.end_sweep(parent, "DONE")


def test_load_runs_without_a_database_creates_none(tmp_path):
    assert load_runs(f"sqlite:///{tmp_path}/absent.db", "architecture").empty
    assert not (tmp_path / "absent.db").exists()


@dataclass
class _Recipe:
    epochs: int = 2
    size: tuple = (48, 32)


def test_flatten_params():
    flat = flatten_params({"train": _Recipe(), "model": {"kind": "cil", "extra": {}}, "bad key!": None})
    assert flat == {"train.epochs": "2", "train.size": "[48, 32]", "model.kind": "cil",
                    "model.extra": "{}", "bad key_": "None"}
    with pytest.raises(SelfdError, match="mapping"):
        flatten_params([1, 2])
    with pytest.raises(SelfdError, match="experiment"):
        Tracker("sqlite:///unused.db")


def dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_end_dead_runs_kills_only_runs_of_gone_processes_on_this_host(uri):
    tracker = Tracker(uri, "selfd/dead_sweep")
    gone = {PID_TAG: dead_pid()}
    parent = tracker.start_sweep("killed sweep", gone)
    with pytest.raises(KeyboardInterrupt):  # leaves the child KILLED: make it RUNNING again below
        with tracker.cell(parent, "orphan", {}, {"cell_key": "o"} | gone):
            raise KeyboardInterrupt
    orphan = tracker._search("attributes.run_name = 'orphan'")[0].info.run_id
    tracker.client.update_run(orphan, "RUNNING")
    tracker.client.create_run(tracker.experiment_id, run_name="untagged",
                              tags={"mlflow.parentRunId": parent})  # a child logged before the pid tags
    tracker.start_sweep("namesake", {PID_TAG: os.getpid(), PROCESS_TAG: "another process"})
    live = tracker.start_sweep("live")  # this process's own
    elsewhere = tracker.start_sweep("elsewhere", gone | {HOST_TAG: socket.gethostname() + "-other"})
    assert tracker.end_dead_runs() == 4  # the dead parent, its two children, the namesake
    assert _status(tracker, "killed sweep") == _status(tracker, "orphan") == _status(tracker, "untagged") == ["KILLED"]
    assert _status(tracker, "namesake") == ["KILLED"]
    assert _status(tracker, "live") == _status(tracker, "elsewhere") == ["RUNNING"]
    assert tracker.end_dead_runs() == 0
    tracker.end_sweep(live)
    tracker.end_sweep(elsewhere)


def test_a_dead_forked_worker_s_cell_is_ended_by_its_parent(uri):
    tracker = Tracker(uri, "selfd/dead_fork")
    parent = tracker.start_sweep("sweep")
    worker = FORK.Process(target=_cell_forever, args=(tracker, parent, "ghost", True))
    worker.start()
    worker.join(20)  # the fork shares this process's token, not its pid
    assert tracker.end_dead_runs() == 1
    assert _status(tracker, "ghost") == ["KILLED"] and _status(tracker, "sweep") == ["RUNNING"]


@pytest.mark.parametrize("content, message", [
    (random.Random(0).randbytes(4096), "not an MLflow/SQLite database"),  # seeded: test ids must not vary
    (b"SQLite format 3\x00" + b"garbage" * 100, "not an MLflow/SQLite database"),  # past the header
    (None, "not a file"),
], ids=["random-bytes", "sqlite-header-then-garbage", "a-folder"])
def test_a_database_that_cannot_work_is_one_line_naming_it(content, message, tmp_path):
    db = tmp_path / "mlflow.db"
    if content is None:
        db.mkdir()
    else:
        db.write_bytes(content)
    with pytest.raises(TrackingError) as info:
        Tracker(f"sqlite:///{db}", "selfd/architecture")
    assert str(info.value).startswith(f"{db}: {message}") and "\n" not in str(info.value)
    assert content is None or db.read_bytes() == content  # left as it was
    with pytest.raises(TrackingError, match="no such folder"):
        Tracker(f"sqlite:///{tmp_path / 'absent' / 'mlflow.db'}", "selfd/architecture")
