"""`python -m selfd.train` = `selfd-train` (selfd/cli/train.py)."""
from selfd.cli.train import main

if __name__ == "__main__":
    main()
