"""`selfd-report` (= `make report`): the tables of one profile from the run exports under
`runs` and the database. The default profile writes <out>/, another one <out>/<profile>/.

    selfd-report
    selfd-report profile=smoke tracking_uri=sqlite:///mlflow.db
"""
from __future__ import annotations

import sys
from dataclasses import dataclass

from selfd.cli.base import parse, run


@dataclass
class ReportArgs:
    tracking_uri: str = ""    # default: sqlite:///mlflow.db (selfd.tracking.DEFAULT_URI)
    out: str = "reports"
    table_dir: str = ""       # the table configs (default: the project's conf/table)
    profile: str = ""         # default: DEFAULT_PROFILE (laptop)
    runs: str = ""            # the run exports (default: <out>/runs)


def command(argv: list[str]) -> None:
    args = parse(ReportArgs, argv, __doc__, old={"tables": "table_dir"})
    # imported after parsing: a bad option fails fast
    from selfd.report.build import DEFAULT_PROFILE, TABLE_DIR, build_report, profile_dir
    from selfd.report.table_conf import load_specs
    from selfd.tracking import DEFAULT_URI
    profile = args.profile or DEFAULT_PROFILE
    table_dir = args.table_dir or TABLE_DIR
    specs = load_specs(table_dir)  # read once: the tables reported and those kept
    written = build_report(args.tracking_uri or DEFAULT_URI, args.out, table_dir, specs, profile=profile,
                           runs_dir=args.runs or None)
    for path in written:
        print(path)
    folder = profile_dir(args.out, profile)
    kept = [spec.name for spec in specs if folder / f"{spec.name}.md" not in written]
    if kept:
        print(f"kept as they were in {folder} (no runs of profile {profile}): {', '.join(kept)}",
              file=sys.stderr)


def main() -> None:
    run(command)


if __name__ == "__main__":
    main()
