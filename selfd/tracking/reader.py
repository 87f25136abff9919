"""Reading finished cell runs back for the report: one record (and one pandas row) per child run.

A record is what a file reports/runs/<profile>/<table>/<run_id>.json holds (selfd/tracking/export.py):
run_id, run_name, parent_run_id, start_time, end_time (ms), tags, params, metrics, scenes (the
`scenes.json` artefact: {prefix: {subset: {scene: {ade, fde, coll, n}}}}, or None) and
config_digest.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from selfd.errors import SelfdError
from selfd.tracking.tracker import PARENT_TAG, _client, sqlite_path

if TYPE_CHECKING:  # pandas loads with the first run table, not with the sweep that names experiments
    import pandas as pd

BASE_COLUMNS = ["run_id", "run_name", "parent_run_id", "start_time", "end_time", "config_digest", "scenes"]
SCENES = "scenes.json"      # per-scene metrics, logged by the sweep's cells (selfd/sweep/cell_log.py)
SEED_PARAM = "seed"         # the only param that differs between the seeds of one config
EXPERIMENT_PREFIX = "selfd/"


def experiment_name(table: str) -> str:
    """The MLflow experiment that holds a table's runs."""
    return f"{EXPERIMENT_PREFIX}{table}"


def config_digest(params: Mapping[str, str]) -> str:
    """A digest of a run's cell config less its seed: runs of one row with one digest are seeds
    of one configuration; an override such as train.lr=3e-4 gives another digest."""
    spec = {str(k): str(v) for k, v in params.items() if k != SEED_PARAM}
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:12]


def _download(client, run_id: str, name: str, tmp: str) -> Path | None:
    os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")  # a bar per small file
    if name not in {a.path for a in client.list_artifacts(run_id)}:
        return None
    return Path(client.download_artifacts(run_id, name, tmp))


def _scenes(client, run_id: str):
    with tempfile.TemporaryDirectory() as tmp:
        if (local := _download(client, run_id, SCENES, tmp)) is None:
            return None
        try:
            return json.loads(local.read_text())
        except ValueError as exc:
            raise SelfdError(f"run {run_id}: artefact {SCENES} is not JSON: {exc}") from None


def _record(client, run) -> dict:
    tags, info = run.data.tags, run.info
    params = {k: str(v) for k, v in run.data.params.items()}
    return {"run_id": info.run_id, "run_name": info.run_name, "parent_run_id": tags[PARENT_TAG],
            "start_time": info.start_time, "end_time": info.end_time,
            "tags": {k: v for k, v in tags.items() if not k.startswith("mlflow.")},
            "params": params, "metrics": {k: float(v) for k, v in run.data.metrics.items()},
            "scenes": _scenes(client, info.run_id), "config_digest": config_digest(params)}


def _unreadable(uri: str, exc: Exception) -> SelfdError:
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return SelfdError(f"{uri}: cannot read tracking runs: {first}")


def _absent(uri: str) -> bool:
    """A sqlite URI whose file does not exist (never created by reading it)."""
    db = sqlite_path(uri)
    return db is not None and not db.is_file()


def table_names(uri: str) -> list[str]:
    """The tables with an experiment (`selfd/<table>`) at `uri`, sorted."""
    if _absent(uri):
        return []
    try:
        found = _client(uri).search_experiments()
    except SelfdError:  # a tracking server that is down or refuses: its own line
        raise
    except Exception as exc:  # MlflowException: an unreadable or out-of-date database
        raise _unreadable(uri, exc) from exc
    return sorted(e.name[len(EXPERIMENT_PREFIX):] for e in found if e.name.startswith(EXPERIMENT_PREFIX))


def run_records(uri: str, table: str) -> list[dict]:
    """Records of the FINISHED child runs of `selfd/<table>` at `uri`; none without a database."""
    if _absent(uri):
        return []
    try:
        client = _client(uri)
        found = client.get_experiment_by_name(experiment_name(table))
        if found is None:
            return []
        runs, token = [], None
        while True:
            page = client.search_runs([found.experiment_id], "attributes.status = 'FINISHED'",
                                      max_results=1000, page_token=token)
            runs.extend(r for r in page if PARENT_TAG in r.data.tags)
            token = page.token
            if not token:
                break
        return [_record(client, r) for r in runs]
    except SelfdError:
        raise
    except Exception as exc:  # MlflowException: an unreadable or out-of-date database
        raise _unreadable(uri, exc) from exc


def records_frame(records: Iterable[dict]) -> pd.DataFrame:
    """Records as the report's run table, oldest first: the BASE_COLUMNS, then `tags.<k>` and
    `params.<k>` (strings) and `metrics.<k>` (floats); `scenes` is an object column."""
    import pandas as pd
    rows = []
    for r in records:
        row = {k: r.get(k) for k in BASE_COLUMNS}
        row.update({f"tags.{k}": v for k, v in r["tags"].items()})
        row.update({f"params.{k}": v for k, v in r["params"].items()})
        row.update({f"metrics.{k}": v for k, v in r["metrics"].items()})
        rows.append(row)
    frame = pd.DataFrame(rows, columns=None if rows else BASE_COLUMNS)
    return frame.sort_values(["start_time", "run_id"], kind="stable").reset_index(drop=True)


def load_runs(uri: str, table: str) -> pd.DataFrame:
    """FINISHED child runs of `selfd/<table>` at `uri` as a run table (records_frame). No
    database or experiment -> no rows (a missing SQLite file is not created)."""
    return records_frame(run_records(uri, table))


def fetch_artifact(uri: str, run_id: str, name: str, dst: str | Path) -> Path | None:
    """Copy artefact `name` of run `run_id` to `dst` (a file path); None when the run has none."""
    if _absent(uri):
        return None
    with tempfile.TemporaryDirectory() as tmp:
        if (local := _download(_client(uri), run_id, name, tmp)) is None:
            return None
        dst = Path(dst)
        dst.parent.mkdir(parents=True, exist_ok=True)
        part = dst.with_name(dst.name + ".part")
        shutil.copyfile(local, part)
        part.replace(dst)  # a reader never sees half a figure
    return dst
