"""`python -m selfd.cache` = `selfd-cache` (selfd/cli/cache.py)."""
from selfd.cli.cache import main

if __name__ == "__main__":
    main()
