"""`python -m selfd.sweep` = `selfd-sweep` (selfd/cli/sweep.py)."""
from selfd.cli.sweep import main

if __name__ == "__main__":
    main()
