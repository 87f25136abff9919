"""The Tracker: one MLflow experiment per table, a parent run per sweep, a child run per cell.

Create the Tracker in the sweep's parent process before workers start: that creates the SQLite
database and the experiment once (parallel workers racing to create them get `database is
locked`, mlflow #4123). The Tracker pickles to (uri, experiment) and reconnects in a worker.
"""
from __future__ import annotations

import contextlib
import json
import logging
import os
import signal
import socket
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from selfd.errors import SelfdError
from selfd.process import locked, pid_alive
from selfd.tracking.params import MAX_TAG_VALUE, clean_tags, clip, command_line, flatten_params, git_state

DEFAULT_URI = "sqlite:///mlflow.db"
PARENT_TAG = "mlflow.parentRunId"
END_STATUSES = ("FINISHED", "FAILED", "KILLED")
# The process that owns a run while it is RUNNING: pid, host and a token unique to the process
# (a pid repeats, e.g. in every fresh container: the token tells this process from a dead namesake;
# a forked child shares the token but not the pid).
PID_TAG, HOST_TAG, PROCESS_TAG = "selfd.pid", "selfd.host", "selfd.process"
DIRTY_TAG, COMMAND_TAG = "selfd.git_dirty", "selfd.command"
CONFIG_FILE = "config.yaml"
_PROCESS = uuid.uuid4().hex
_BATCH = 100  # MLflow's limit on params (and tags) per log_batch call
BUSY_WAIT_S = 120.0  # how long a write waits for a database other processes keep busy
_SQLITE_HEADER = b"SQLite format 3\x00"
_opened: set[str] = set()  # sqlite stores whose schema this process has seen created


class TrackingError(SelfdError):
    """The tracking store cannot be opened, read or written (e.g. a garbage mlflow.db)."""


class Terminated(SystemExit):
    """SIGTERM arrived inside a cell: it is marked KILLED and the process exits with 128 + 15."""


def sqlite_path(uri: str) -> Path | None:
    """The database file of a `sqlite:///path` URI, None for other URIs."""
    if not uri.startswith("sqlite:///"):
        return None
    return Path(uri[len("sqlite:///"):]).resolve()


def store_error(uri: str, exc: Exception) -> TrackingError:
    """One line naming the database (or URI) for an MLflow / SQLAlchemy failure."""
    where = sqlite_path(uri) or uri
    first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
    if "not a database" in first:
        return TrackingError(f"{where}: not an MLflow/SQLite database")
    return TrackingError(f"{where}: MLflow tracking store failed: {first[:300]}")


def check_database(uri: str) -> None:
    """A `sqlite:///` database that cannot work, in one line before MLflow retries it for minutes."""
    if uri.startswith(("http://", "https://")):  # a tracking server: it answers, in one line if not
        from selfd.tracking.server import check_server
        return check_server(uri)
    db = sqlite_path(uri)
    if db is None:
        return
    if db.exists() and not db.is_file():
        raise TrackingError(f"{db}: not a file (the MLflow database of tracking_uri={uri})")
    if not db.parent.is_dir():
        raise TrackingError(f"{db.parent}: no such folder for the MLflow database of tracking_uri={uri}")
    if db.is_file() and db.stat().st_size:
        with db.open("rb") as f:
            if f.read(16) != _SQLITE_HEADER:
                raise TrackingError(f"{db}: not an MLflow/SQLite database")


@contextlib.contextmanager
def _store(uri: str):
    """Around MLflow calls only (never user code): their errors become a TrackingError."""
    try:
        yield
    except SelfdError:
        raise
    except Exception as exc:
        raise store_error(uri, exc) from exc


def _client(uri: str):
    # No connection pool: forked workers then share no open SQLite connection with the parent.
    os.environ.setdefault("MLFLOW_SQLALCHEMYSTORE_POOLCLASS", "NullPool")
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")  # a benchmark suite phones no one
    logging.getLogger("mlflow.store.db.utils").setLevel(logging.WARNING)  # one line per worker
    if uri.startswith(("http://", "https://")):  # a tracking server: probed once per process
        from selfd.tracking.server import check_server
        check_server(uri)
    from mlflow.tracking import MlflowClient
    if (db := sqlite_path(uri)) is None or uri in _opened:
        return MlflowClient(tracking_uri=uri)
    # MLflow creates (or migrates) the schema when a process first opens the store: sweeps started
    # together would race to create its tables ("table ... already exists", "duplicate column"),
    # so one process at a time opens it, under a lock beside the database
    with locked(db.with_name(db.name + ".lock")), _store(uri):
        client = MlflowClient(tracking_uri=uri)
        client.search_experiments(max_results=1)
    _opened.add(uri)
    return client


def _retry(uri: str, call, *args, **kwargs):
    """Run a write; on SQLite's `database is locked` (another sweep writing: each try already
    waits SQLite's own 5 s) wait a little and try again, for BUSY_WAIT_S in all."""
    start, pause = time.monotonic(), 0.2
    while True:
        try:
            with _store(uri):
                return call(*args, **kwargs)
        except TrackingError as exc:  # MlflowException wraps the OperationalError
            if "database is locked" not in str(exc):
                raise
            if (waited := time.monotonic() - start) + pause > BUSY_WAIT_S:
                raise TrackingError(f"{sqlite_path(uri) or uri}: database is locked: other processes kept it "
                                    f"busy for {waited:.0f} s (selfd waits up to {BUSY_WAIT_S:g} s)") from exc
            time.sleep(pause)
            pause = min(2 * pause, 5.0)


@contextlib.contextmanager
def _sigterm_raises():
    """Inside the block SIGTERM raises Terminated (main thread only: signals go there)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise Terminated(128 + signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@dataclass
class DatasetRecord:
    """A store or pseudo-labelled set a run read, for MLflow's dataset inputs (`log_input`)."""

    name: str             # e.g. nuscenes_boston/train
    digest: str           # the content digest (MLflow keeps 36 characters; the tag the whole)
    path: str             # where it lies (the source MLflow shows)
    context: str          # training | evaluation | unlabelled | pseudo-labels
    profile: dict = field(default_factory=dict)  # counts: samples, labelled, ...
    tags: dict = field(default_factory=dict)


def _ms(seconds: float | None) -> int | None:
    return None if seconds is None else int(seconds * 1000)


class CellRun:
    """A run of the tracker (a cell's child run, or a sweep's parent) to log into."""

    def __init__(self, client, run_id: str, uri: str):
        self._client, self.run_id, self.uri = client, run_id, uri

    def log_metrics(self, metrics: dict[str, float], step: int = 0) -> None:
        """Metrics named `<target>/<subset>/<metric>`; None counts as NaN (a subset with no samples)."""
        now = time.time()
        self.log_curves({k: [(step, v, now)] for k, v in metrics.items()})

    def log_curves(self, curves: dict[str, list[tuple[int, float | None, float]]]) -> None:
        """Metric histories: name -> [(step, value, time in s)], e.g. a loss term per epoch."""
        from mlflow.entities import Metric
        items = [Metric(k, float("nan") if v is None else float(v), _ms(t), int(step))
                 for k, points in curves.items() for step, v, t in points]
        for i in range(0, len(items), 1000):
            _retry(self.uri, self._client.log_batch, self.run_id, metrics=items[i:i + 1000])

    def log_datasets(self, datasets: list[DatasetRecord]) -> None:
        """Dataset inputs (the run page's Datasets): name, digest, source path, counts, context."""
        from mlflow.entities import Dataset, DatasetInput, InputTag
        inputs = []
        for d in datasets:
            entity = Dataset(name=d.name, digest=d.digest[:36], source_type="local",
                             source=json.dumps({"uri": d.path}), profile=json.dumps(d.profile, sort_keys=True))
            tags = {"mlflow.data.context": d.context, "selfd.digest": d.digest, **d.tags}
            inputs.append(DatasetInput(entity, [InputTag(k, v) for k, v in clean_tags(tags).items()]))
        if inputs:
            _retry(self.uri, self._client.log_inputs, self.run_id, datasets=inputs)

    def log_config(self, config: dict, name: str = CONFIG_FILE) -> None:
        """A resolved config as a YAML artefact."""
        import yaml
        with _store(self.uri):
            self._client.log_text(self.run_id, yaml.safe_dump(config, sort_keys=False), name)

    def set_tags(self, tags: dict) -> None:
        from mlflow.entities import RunTag
        items = [RunTag(k, v) for k, v in clean_tags(tags).items()]
        for i in range(0, len(items), _BATCH):
            _retry(self.uri, self._client.log_batch, self.run_id, tags=items[i:i + _BATCH])

    def log_params(self, params: dict) -> None:
        """A resolved config, flattened to dotted keys (MLflow params cannot change once logged)."""
        from mlflow.entities import Param
        items = [Param(k, v) for k, v in flatten_params(params).items()]
        for i in range(0, len(items), _BATCH):
            _retry(self.uri, self._client.log_batch, self.run_id, params=items[i:i + _BATCH])

    def log_artifact(self, path: str | Path, artifact_path: str | None = None) -> None:
        """Copy a small file (metrics JSON, a figure) into the run's artefacts."""
        if not Path(path).is_file():
            raise SelfdError(f"{path}: artefact to log does not exist")
        with _store(self.uri):
            self._client.log_artifact(self.run_id, str(path), artifact_path)


class Tracker:
    """MLflow tracking of one table's experiment (`selfd/<table>`) at `uri`."""

    def __init__(self, uri: str = DEFAULT_URI, experiment: str | None = None):
        if not experiment:
            raise SelfdError("Tracker: an experiment name is required (e.g. selfd/architecture)")
        self.uri, self.experiment = uri, experiment
        self._pid, self._conn = None, None
        check_database(uri)
        with _store(uri):
            self.experiment_id = self._ensure_experiment()

    def __getstate__(self):
        return {"uri": self.uri, "experiment": self.experiment, "experiment_id": self.experiment_id}

    def __setstate__(self, state):
        self.__dict__.update(state, _pid=None, _conn=None)

    @property
    def client(self):
        """An MlflowClient for this process (a forked or unpickled copy opens its own)."""
        if self._pid != os.getpid():
            self._conn, self._pid = _client(self.uri), os.getpid()
        return self._conn

    def _ensure_experiment(self) -> str:
        found = self.client.get_experiment_by_name(self.experiment)
        if found is None:
            db = sqlite_path(self.uri)
            where = str(db.parent / "mlartifacts" / self.experiment.replace("/", "_")) if db else None
            try:
                return _retry(self.uri, self.client.create_experiment, self.experiment, artifact_location=where)
            except Exception:  # another process created it first
                found = self.client.get_experiment_by_name(self.experiment)
                if found is None:
                    raise
        if found.lifecycle_stage == "deleted":
            self.client.restore_experiment(found.experiment_id)
        return found.experiment_id

    def _default_tags(self, tags: dict | None) -> dict:
        commit, dirty = git_state()  # the commit tag is a hash or absent; dirtiness its own tag
        git = {"mlflow.source.git.commit": commit, DIRTY_TAG: str(dirty).lower()} if dirty is not None else {}
        return {"git_commit": commit, **git,
                "mlflow.source.type": "LOCAL", "mlflow.source.name": command_line()[:500],
                COMMAND_TAG: command_line(), PID_TAG: os.getpid(), HOST_TAG: socket.gethostname(),
                PROCESS_TAG: _PROCESS, **(tags or {})}

    def start_sweep(self, name: str, tags: dict | None = None) -> str:
        """Open the parent run of one sweep invocation; returns its run id. The run is named
        `<name> <month-day time> <run id prefix>`: readable, and unique among sweeps of a table."""
        run = _retry(self.uri, self.client.create_run, self.experiment_id, run_name=name,
                     tags=clean_tags(self._default_tags(tags)))
        run_id = run.info.run_id
        stamp = time.strftime("%m-%d %H:%M:%S", time.localtime(run.info.start_time / 1000))
        _retry(self.uri, self.client.update_run, run_id, name=f"{name} {stamp} {run_id[:6]}")
        return run_id

    def run(self, run_id: str) -> CellRun:
        """A handle to log into an existing run (e.g. the sweep's parent: its config)."""
        return CellRun(self.client, run_id, self.uri)

    def end_sweep(self, parent_run_id: str, status: str = "FINISHED") -> int:
        """Close the parent; children still RUNNING (their worker died) become KILLED (their count)."""
        if status not in END_STATUSES:
            raise SelfdError(f"end_sweep status {status!r}: expected one of {', '.join(END_STATUSES)}")
        running = self._search(f"tags.`{PARENT_TAG}` = '{parent_run_id}' AND attributes.status = 'RUNNING'")
        for run in running:
            _retry(self.uri, self.client.set_terminated, run.info.run_id, "KILLED")
        _retry(self.uri, self.client.set_terminated, parent_run_id, status)
        return len(running)

    def end_dead_runs(self) -> int:
        """Mark KILLED every RUNNING run of this host whose process is gone (a SIGKILLed or
        crashed sweep), children of such a parent too; returns how many runs that ended."""
        dead = [r for r in self._search(f"attributes.status = 'RUNNING' AND tags.`{HOST_TAG}` = "
                                        f"'{socket.gethostname()}'") if self._owner_gone(r)]
        ended = 0
        for run in sorted(dead, key=lambda r: PARENT_TAG not in r.data.tags):  # children first
            if PARENT_TAG in run.data.tags:
                _retry(self.uri, self.client.set_terminated, run.info.run_id, "KILLED")
                ended += 1
            else:  # and its RUNNING children that carry no pid (logged before these tags)
                ended += 1 + self.end_sweep(run.info.run_id, "KILLED")
        return ended

    @staticmethod
    def _owner_gone(run) -> bool:
        pid = run.data.tags.get(PID_TAG, "")
        if not pid.isdigit():
            return False
        if int(pid) == os.getpid():  # this process's own run, or a dead namesake's (pids repeat)
            return run.data.tags.get(PROCESS_TAG) != _PROCESS
        return not pid_alive(int(pid))

    @contextlib.contextmanager
    def cell(self, parent_run_id: str, run_name: str, params: dict, tags: dict | None = None,
             span: tuple[float, float] | None = None):
        """A child run for one cell and seed; FINISHED if the block returns, FAILED on an
        exception, KILLED on KeyboardInterrupt or SIGTERM (the exception is re-raised).
        `span`: (start, end) in epoch seconds of the work the run stands for (it is logged after
        the work is done); without it the run lasts as long as its logging."""
        child_tags = self._default_tags(tags)
        child_tags[PARENT_TAG] = parent_run_id
        start, end = span or (None, None)
        created = _retry(self.uri, self.client.create_run, self.experiment_id, run_name=run_name,
                         start_time=_ms(start), tags=clean_tags(child_tags))
        run = CellRun(self.client, created.info.run_id, self.uri)
        status = "KILLED"
        try:
            with _sigterm_raises():
                run.log_params(params)
                yield run
            status = "FINISHED"
        except Exception as exc:
            status = "FAILED"
            run.set_tags({"error": clip(f"{type(exc).__name__}: {exc}", MAX_TAG_VALUE)})
            raise
        finally:
            _retry(self.uri, self.client.set_terminated, run.run_id, status,
                   end_time=_ms(end) if status == "FINISHED" else None)

    def _search(self, filter_string: str, max_results: int | None = None) -> list:
        runs, token = [], None
        while True:
            with _store(self.uri):
                page = self.client.search_runs([self.experiment_id], filter_string,
                                               max_results=max_results or 1000, page_token=token)
            runs.extend(page)
            token = page.token
            if not token or (max_results and len(runs) >= max_results):
                return runs

    @staticmethod
    def _check_key(cell_key: str) -> str:
        if not cell_key or "'" in cell_key or "\\" in cell_key:
            raise SelfdError(f"cell_key {cell_key!r}: must be non-empty, without quotes or backslashes")
        return cell_key

    def finished_cell(self, cell_key: str) -> bool:
        """Whether a FINISHED child run with tag cell_key exists in this experiment."""
        flt = f"tags.cell_key = '{self._check_key(cell_key)}' AND attributes.status = 'FINISHED'"
        return bool(self._search(flt, max_results=1))

    def finished_cells(self) -> set[str]:
        """The cell_key of every FINISHED child run (one query for a whole table)."""
        runs = self._search("attributes.status = 'FINISHED'")
        return {r.data.tags["cell_key"] for r in runs if "cell_key" in r.data.tags}
