"""Which cells a table's experiment holds FINISHED, read from a SQLite store without MLflow.

A rerun of a finished table needs only this answer (docs/ARCHITECTURE.md, Start-up), and MLflow's
import and SQLAlchemy store take seconds; a read-only query of its tables takes milliseconds.
Whatever this cannot answer safely it leaves to the Tracker (None): a store that is not a SQLite
file, no database yet, a table it does not know, or a RUNNING run (the Tracker may have to end it).
"""
from __future__ import annotations

import sqlite3
from contextlib import closing

from selfd.tracking.tracker import sqlite_path

_ACTIVE = "e.name = ? AND e.lifecycle_stage = 'active' AND r.lifecycle_stage = 'active'"
_FINISHED = ("SELECT t.value FROM runs r JOIN experiments e ON e.experiment_id = r.experiment_id "
             "JOIN tags t ON t.run_uuid = r.run_uuid "
             f"WHERE {_ACTIVE} AND r.status = 'FINISHED' AND t.key = 'cell_key'")
_RUNNING = ("SELECT COUNT(*) FROM runs r JOIN experiments e ON e.experiment_id = r.experiment_id "
            f"WHERE {_ACTIVE} AND r.status = 'RUNNING'")


def finished_cells(uri: str, experiments: list[str]) -> dict[str, set[str]] | None:
    """experiment -> the cell_key of each of its FINISHED active runs; None where only MLflow can say."""
    db = sqlite_path(uri)
    if db is None or not db.is_file():
        return None
    try:
        with closing(sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)) as conn:
            if any(conn.execute(_RUNNING, (name,)).fetchone()[0] for name in experiments):
                return None
            return {name: {v for (v,) in conn.execute(_FINISHED, (name,))} for name in experiments}
    except sqlite3.Error:  # not a database, another schema, locked past the timeout: ask MLflow
        return None
