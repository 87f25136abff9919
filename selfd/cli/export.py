"""`selfd-export` (= `make export`): each FINISHED child run of profile `profile` of each table
-> <out>/<profile>/<table>/<run_id>.json (a file per run, rewritten only when it changed, so
rerunning it is harmless). Commit those files: `make report` rebuilds the tables from them without the database.

    selfd-export
    selfd-export profile=smoke tables=[architecture,pseudo_labeling]
"""
from __future__ import annotations

from dataclasses import dataclass

from selfd.cli.base import parse, run


@dataclass
class ExportArgs:
    tracking_uri: str = ""    # default: sqlite:///mlflow.db (selfd.tracking.DEFAULT_URI)
    out: str = ""             # default: reports/runs (selfd.tracking.export.RUNS_DIR)
    profile: str = ""         # default: the report's default profile (laptop); smoke only when asked
    tables: tuple[str, ...] = ()  # table names (default: every selfd/ experiment)


def command(argv: list[str]) -> None:
    args = parse(ExportArgs, argv, __doc__)
    from selfd.report.build import DEFAULT_PROFILE
    from selfd.tracking import DEFAULT_URI
    from selfd.tracking.export import RUNS_DIR, export_runs
    out, profile = args.out or RUNS_DIR, args.profile or DEFAULT_PROFILE
    written = export_runs(args.tracking_uri or DEFAULT_URI, out, profile, list(args.tables) or None)
    for path, count in written:
        print(f"{path}: {count} runs")
    if not written:
        print(f"{out}: up to date (no new runs of profile {profile})")


def main() -> None:
    run(command)


if __name__ == "__main__":
    main()
