"""A remote MLflow tracking server as the store (`tracking_uri=http://host:port`, docs/ARCHITECTURE.md,
Tracking stores): sweeps on every executor, selfd-export, selfd-report and the ending of a dead
sweep's runs through a real `mlflow server`; a server that is down or is not MLflow is one line."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
from mlflow_server import free_port, mlflow_server
from test_faults import ONE_CELL, sweep_lines
from test_sweep import SMOKE, _wait_for, count
from test_tracking import dead_pid

from selfd.cli import export as export_cli
from selfd.cli import report as report_cli
from selfd.cli import sweep as sweep_cli
from selfd.stages import Cache
from selfd.tracking import Tracker
from selfd.tracking.tracker import PARENT_TAG, PID_TAG

EXECUTORS = {  # executor -> (its overrides, the cell it runs: each a new one, sharing the cache)
    "local": ([], "rows=[bev_none]"),
    "processes": (["executor=processes", "executor.workers=2"], "rows=[bev_speed]"),
    "slurm": (["executor=slurm", "executor.cluster=local", "executor.poll_s=0.2"], "rows=[bev_none]"),
}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with mlflow_server(tmp_path_factory.mktemp("server")) as url:
        yield url


class _NotMlflow(BaseHTTPRequestHandler):
    status, body = 404, b"<html>not here</html>"

    def do_GET(self):
        self.send_response(self.status)
        self.end_headers()
        self.wfile.write(self.body)

    def log_message(self, *args):
        pass


@pytest.fixture
def other_server():
    """start(status, body) -> the URL of a web server that is not MLflow."""
    servers = []

    def start(status: int, body: bytes) -> str:
        handler = type("Handler", (_NotMlflow,), {"status": status, "body": body})
        servers.append(ThreadingHTTPServer(("127.0.0.1", 0), handler))
        threading.Thread(target=servers[-1].serve_forever, daemon=True).start()
        return f"http://127.0.0.1:{servers[-1].server_address[1]}"
    yield start
    for s in servers:
        s.shutdown()


def _commands(uri: str, tmp_path) -> dict[str, tuple]:
    return {"sweep": (sweep_cli.main, [*ONE_CELL, f"tracking_uri={uri}"]),
            "export": (export_cli.main, [f"tracking_uri={uri}", f"out={tmp_path / 'runs'}", "profile=smoke"]),
            "report": (report_cli.main, [f"tracking_uri={uri}", f"out={tmp_path / 'reports'}", "profile=smoke"])}


@pytest.mark.parametrize("command", ["sweep", "export", "report"])
@pytest.mark.parametrize("answer, reason", [
    (None, "no tracking server answers (connection refused); start one: README, Tracking server"),
    ((404, b"<html>not here</html>"), "not an MLflow tracking server (HTTP 404 for /health)"),
    ((200, b"<html>a web page</html>"), "not an MLflow tracking server (/api/2.0/mlflow/experiments/search "
                                        "returned no JSON)"),
    ((403, b"no"), "the server refused the request: HTTP 403 Forbidden (set MLFLOW_TRACKING_TOKEN or "
                   "MLFLOW_TRACKING_USERNAME and MLFLOW_TRACKING_PASSWORD)"),
])
def test_a_server_down_or_not_mlflow_is_one_line(command, answer, reason, other_server, tmp_path, monkeypatch,
                                                 run_cli):
    monkeypatch.chdir(tmp_path)
    uri = other_server(*answer) if answer else f"http://127.0.0.1:{free_port()}"
    main, args = _commands(uri, tmp_path)[command]
    code, _, err = run_cli(main, *args)
    assert (code, [ln for ln in err.splitlines() if ln.strip()]) == (2, [f"error: {uri}: {reason}"])
    assert not [p.name for p in tmp_path.iterdir()]  # no cache, database, export or report


def test_sweeps_export_and_report_through_a_server(server, tmp_path, monkeypatch, run_cli):
    monkeypatch.chdir(tmp_path)
    dead = Tracker(server, "selfd/architecture")  # a sweep killed on this host: its run stays RUNNING
    dead_run = dead.start_sweep("killed sweep")
    dead.client.set_tag(dead_run, PID_TAG, str(dead_pid()))
    for name, (executor, rows) in EXECUTORS.items():
        extra = ["eval_image=grey"] if name == "slurm" else []  # a new cell: one evaluation, one job
        code, err, out = sweep_lines(run_cli, [*ONE_CELL, rows, *executor, *extra, f"tracking_uri={server}"])
        assert code == 0, (name, err[-5:])
        assert "1 logged FINISHED" in out, (name, out)
        if name == "local":
            assert "1 RUNNING run of dead sweep processes marked KILLED" in out
    assert list((tmp_path / "cache" / "submitit").glob("*_result.pkl"))  # the slurm sweep's ran as jobs
    assert not (tmp_path / "mlflow.db").exists() and not (tmp_path / "mlartifacts").exists()  # all on the server

    client = dead.client
    every = client.search_runs([dead.experiment_id])
    children = [r for r in every if PARENT_TAG in r.data.tags]
    assert sorted(r.info.status for r in children) == ["FINISHED"] * 3
    assert client.get_run(dead_run).info.status == "KILLED"
    assert all(any(a.path.endswith("-metrics.json") for a in client.list_artifacts(r.info.run_id)) for r in children)

    code, out, err = run_cli(export_cli.main, f"tracking_uri={server}", f"out={tmp_path / 'runs'}", "profile=smoke")
    assert code == 0, err
    exported = list((tmp_path / "runs" / "smoke" / "architecture").glob("*.json"))
    assert sorted(json.loads(p.read_text())["run_id"] for p in exported) == sorted(r.info.run_id for r in children)
    code, out, err = run_cli(report_cli.main, f"tracking_uri={server}", f"out={tmp_path / 'reports'}", "profile=smoke",
                             f"runs={tmp_path / 'runs'}")
    assert code == 0, err
    table = (tmp_path / "reports" / "smoke" / "architecture.md").read_text()
    assert "bev_none" in table and "bev_speed" in table


def test_killed_sweep_against_a_server_reruns_every_cell_once(server, tmp_path):
    cmd = [sys.executable, "-m", "selfd.sweep", "+table=architecture", *SMOKE, "rows=[bev_command,bev_command_speed]",
           "targets=[nuscenes_singapore]", "train.epochs=4", f"tracking_uri={server}"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    cache, train_dir = Cache(tmp_path / "cache"), tmp_path / "cache" / "train"
    # kill -9 in the second cell's training, once its first epoch wrote the resume point
    _wait_for(lambda: count(cache, "started", "train") == 2 and any(train_dir.glob(".tmp-*/last.pt")), proc,
              timeout=240)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "1 logged FINISHED, 1 skipped (already FINISHED)" in done.stdout
    assert "1 RUNNING run of dead sweep processes marked KILLED" in done.stdout
    computed = [e["key"] for e in cache.events() if e["event"] == "computed"]
    assert len(computed) == len(set(computed))  # nothing computed twice
    client = Tracker(server, "selfd/architecture").client
    experiment = client.get_experiment_by_name("selfd/architecture").experiment_id
    rows = [r.data.tags["row"] for r in client.search_runs([experiment], "attributes.status = 'FINISHED'")
            if PARENT_TAG in r.data.tags]
    assert sorted(r for r in rows if r.startswith("bev_command")) == ["bev_command", "bev_command_speed"]
