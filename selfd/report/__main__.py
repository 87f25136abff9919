"""`python -m selfd.report [tracking_uri=sqlite:///mlflow.db] [out=reports]` (= `make report`)."""
from __future__ import annotations

from dataclasses import dataclass

from selfd.cli import parse, run
from selfd.tracking import DEFAULT_URI


@dataclass
class ReportArgs:
    tracking_uri: str = DEFAULT_URI
    out: str = "reports"
    tables: str = ""          # the table configs (default: the project's conf/table)


def main(argv: list[str]) -> None:
    args = parse(ReportArgs, argv)
    from selfd.report.build import TABLE_DIR, build_report  # after parsing: a bad option fails fast
    for path in build_report(args.tracking_uri, args.out, args.tables or TABLE_DIR):
        print(path)


if __name__ == "__main__":
    run(main)
