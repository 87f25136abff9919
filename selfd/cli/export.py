"""`selfd-export [tracking_uri=sqlite:///mlflow.db] [out=reports/runs]
[profile=laptop] [tables=a,b]` (= `make export`): each FINISHED child run of profile `profile`
of each table -> <out>/<profile>/<table>.jsonl (merged by run_id, so rerunning it is harmless).
Commit those files: `make report` rebuilds the tables from them without the database."""
from __future__ import annotations

from dataclasses import dataclass

from selfd.cli.base import parse, run
from selfd.tracking import DEFAULT_URI
from selfd.tracking.export import RUNS_DIR


@dataclass
class ExportArgs:
    tracking_uri: str = DEFAULT_URI
    out: str = RUNS_DIR
    profile: str = ""         # default: the report's default profile (laptop); smoke only when asked
    tables: str = ""          # comma-separated table names (default: every selfd/ experiment)


def command(argv: list[str]) -> None:
    args = parse(ExportArgs, argv)
    from selfd.report.build import DEFAULT_PROFILE
    from selfd.tracking.export import export_runs
    tables = [t for t in args.tables.split(",") if t] or None
    written = export_runs(args.tracking_uri, args.out, args.profile or DEFAULT_PROFILE, tables)
    for path, count in written:
        print(f"{path}: {count} runs")
    if not written:
        print(f"{args.out}: up to date (no new runs of profile {args.profile or DEFAULT_PROFILE})")


def main() -> None:
    run(command)


if __name__ == "__main__":
    main()
