"""`python -m selfd.report` = `selfd-report` (selfd/cli/report.py)."""
from selfd.cli.report import main

if __name__ == "__main__":
    main()
