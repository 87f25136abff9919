"""Reading finished cell runs back for the report: one pandas row per child run."""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from selfd.errors import SelfdError
from selfd.tracking.tracker import PARENT_TAG, _client, sqlite_path

BASE_COLUMNS = ["run_id", "run_name", "parent_run_id", "start_time"]


def experiment_name(table: str) -> str:
    """The MLflow experiment that holds a table's runs."""
    return f"selfd/{table}"


def _row(run) -> dict:
    tags = run.data.tags
    row = {"run_id": run.info.run_id, "run_name": run.info.run_name,
           "parent_run_id": tags[PARENT_TAG], "start_time": run.info.start_time}
    row.update({f"tags.{k}": v for k, v in tags.items() if not k.startswith("mlflow.")})
    row.update({f"params.{k}": str(v) for k, v in run.data.params.items()})
    row.update({f"metrics.{k}": float(v) for k, v in run.data.metrics.items()})
    return row


def load_runs(uri: str, table: str) -> pd.DataFrame:
    """FINISHED child runs of `selfd/<table>` at `uri`, oldest first.

    Columns: run_id, run_name, parent_run_id, start_time (ms), then `tags.<k>` and
    `params.<k>` (strings) and `metrics.<k>` (floats). No database or experiment -> no rows
    (a missing SQLite file is not created).
    """
    db = sqlite_path(uri)
    if db is not None and not db.is_file():
        return pd.DataFrame(columns=BASE_COLUMNS)
    try:
        client = _client(uri)
        found = client.get_experiment_by_name(experiment_name(table))
        if found is None:
            return pd.DataFrame(columns=BASE_COLUMNS)
        runs, token = [], None
        while True:
            page = client.search_runs([found.experiment_id], "attributes.status = 'FINISHED'",
                                      max_results=1000, page_token=token)
            runs.extend(r for r in page if PARENT_TAG in r.data.tags)
            token = page.token
            if not token:
                break
    except Exception as exc:  # MlflowException: an unreadable or out-of-date database
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise SelfdError(f"{uri}: cannot read tracking runs: {first}") from exc
    frame = pd.DataFrame([_row(r) for r in runs], columns=None if runs else BASE_COLUMNS)
    return frame.sort_values("start_time", kind="stable").reset_index(drop=True)


def fetch_artifact(uri: str, run_id: str, name: str, dst: str | Path) -> Path | None:
    """Copy artefact `name` of run `run_id` to `dst` (a file path); None when the run has none."""
    import shutil
    import tempfile

    client = _client(uri)
    if name not in {a.path for a in client.list_artifacts(run_id)}:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        local = client.download_artifacts(run_id, name, tmp)
        dst = Path(dst)
        dst.parent.mkdir(parents=True, exist_ok=True)
        part = dst.with_name(dst.name + ".part")
        shutil.copyfile(local, part)
        part.replace(dst)  # a reader never sees half a figure
    return dst
