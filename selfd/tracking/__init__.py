"""MLflow tracking: experiments per table, parent/child runs, params, metrics, artefacts.

The only package of selfd that imports mlflow (lazily, on first use).
"""
from selfd.tracking.params import flatten_params, git_commit
from selfd.tracking.reader import experiment_name, fetch_artifact, load_runs
from selfd.tracking.tracker import DEFAULT_URI, CellRun, Terminated, Tracker

__all__ = ["DEFAULT_URI", "CellRun", "Terminated", "Tracker", "experiment_name", "flatten_params",
           "fetch_artifact", "git_commit", "load_runs"]
