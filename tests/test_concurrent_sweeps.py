"""Sweeps started at once on one fresh folder (one cache, one SQLite store): the store is created
once, shared stages are computed once and every cell is FINISHED once (docs/ARCHITECTURE.md,
Tracking stores)."""
from __future__ import annotations

import subprocess
import sys

import pytest
from test_sweep import SMOKE, runs

from selfd.stages import Cache
from selfd.sweep.cell_log import CELL_LOCKS, log_cell
from selfd.tracking import tracker as tracking
from selfd.tracking.tracker import TrackingError

SWEEPS = 3
CELLS = ["+table=architecture", *SMOKE, "rows=[bev_none,bev_speed]", "targets=[nuscenes_singapore]"]


def test_sweeps_started_together_share_the_store_the_stages_and_the_cells(tmp_path):
    cmd = [sys.executable, "-m", "selfd.sweep", *CELLS]
    procs = [subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(SWEEPS)]
    done = [(*p.communicate(timeout=300), p.returncode) for p in procs]
    for out, err, code in done:
        assert code == 0, err[-3000:]
        assert "Traceback" not in err and "already exists" not in err, err[-3000:]
    parents, children = runs(tmp_path, "architecture")
    # a sweep that finds every cell FINISHED when it starts opens no parent run
    assert {r.info.status for r in parents} == {"FINISHED"} and 1 <= len(parents) <= SWEEPS
    logged = [int(out.split(" logged FINISHED")[0].rsplit(" ", 1)[1]) for out, _, _ in done]
    assert sum(logged) == 2  # the cells' summaries count each once, the others as skipped
    assert sorted((r.data.tags["row"], r.info.status) for r in children) == [
        ("bev_none", "FINISHED"), ("bev_speed", "FINISHED")]  # once each, by whichever sweep got there first
    computed = [e["key"] for e in Cache(tmp_path / "cache").events() if e["event"] == "computed"]
    assert computed and len(computed) == len(set(computed))  # no stage computed twice


def test_a_busy_database_waits_a_bounded_time_and_names_itself(tmp_path, monkeypatch):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    calls = []

    def busy():
        calls.append(1)
        raise RuntimeError("(sqlite3.OperationalError) database is locked")

    monkeypatch.setattr(tracking, "BUSY_WAIT_S", 1.0)
    with pytest.raises(TrackingError, match=rf"^{tmp_path / 'mlflow.db'}: database is locked: other processes "
                                            r"kept it busy for \d+ s \(selfd waits up to 1 s\)$"):
        tracking._retry(uri, busy)
    assert len(calls) >= 3  # retried, then gave up


def test_a_cell_another_sweep_finished_is_not_logged_again(tmp_path):
    class Finished:  # a store where the cell is FINISHED already
        def finished_cell(self, key):
            return True

        def cell(self, *args, **kwargs):
            raise AssertionError("logged twice")

    cell = type("C", (), {"key": "abc"})()
    assert log_cell(Finished(), "parent", cell, Cache(tmp_path), None) is None  # not logged: skipped
    assert (tmp_path / CELL_LOCKS / "abc.lock").is_file()
