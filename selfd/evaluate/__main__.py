"""`python -m selfd.evaluate` = `selfd-evaluate` (selfd/cli/evaluate.py)."""
from selfd.cli.evaluate import main

if __name__ == "__main__":
    main()
