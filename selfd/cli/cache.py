"""`selfd-cache` (or `python -m selfd.cache`): see, prune and check the stage cache.

    selfd-cache du [cache_dir=cache]                    # size per stage and in total
    selfd-cache verify train/2e0fbd [cache_dir=cache] [device=cpu] [threads=1]
    selfd-cache gc +table=architecture [profile=smoke ...] [--dry-run]

verify recomputes one entry into a temp dir from its recorded config, inputs and runtime and
prints one line: match (exit 0) or mismatch (exit 1). gc keeps what the table's current cells
reference (the sweep's own overrides choose them; +table=all keeps every table's, and the
cache is the composed cache_dir) and removes every other entry, incomplete entries and temp
dirs of dead workers. Bad input: one `error:` line, exit 2.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

from selfd import cache as housekeeping
from selfd.cli.base import parse, run
from selfd.errors import SelfdError
from selfd.stages import Cache


@dataclass
class Where:
    cache_dir: str = "cache"


@dataclass
class VerifyOptions:
    cache_dir: str = "cache"
    device: str | None = None  # default: the device the entry was computed on
    threads: int | None = None  # default: the torch threads it was computed with


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse would print its usage first)
        raise SelfdError(f"{self.prog}: {message}")


def human(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    raise AssertionError


def du(args) -> int:
    cache = Cache(parse(Where, args.options).cache_dir)
    if not cache.root.is_dir():
        raise SelfdError(f"cache_dir={cache.root}: no such folder")
    rows = housekeeping.usage(cache)
    print(f"{'stage':<14}{'entries':>8}{'other':>7}{'size':>11}")
    for u in rows:
        print(f"{u.stage:<14}{len(u.entries):>8}{len(u.other):>7}{human(u.bytes):>11}")
    total = housekeeping.size_of(cache.root)  # also the stage log, locks and any other folder
    print(f"{'total':<14}{sum(len(u.entries) for u in rows):>8}{sum(len(u.other) for u in rows):>7}"
          f"{human(total):>11}   ({cache.root}; other: temp dirs and incomplete entries)")
    return 0


def verify(args) -> int:
    opts = parse(VerifyOptions, args.options)
    v = housekeeping.verify(Cache(opts.cache_dir), args.ref, device=opts.device, threads=opts.threads)
    if v.match:
        print(f"{v.ref}: match (digest {v.entry[:16]}, recomputed in {v.wall_s:.1f} s)")
        return 0
    why = (f"the entry changed since it was made (recorded {v.recorded[:16]}, now {v.entry[:16]})"
           if v.recorded not in (None, v.entry) else f"entry {v.entry[:16]}, recomputed {v.recomputed[:16]}")
    ran = "".join(f"; recomputed with {k}={new}, not the recorded {old}" for k, (old, new) in v.changed.items())
    print(f"{v.ref}: mismatch ({why}{ran})")
    return 1


def gc(args) -> int:
    from selfd.cli.sweep import check_table_choice
    from selfd.sweep.cells import expand  # Hydra only when a table is asked for
    check_table_choice(args.overrides)
    cells = expand(args.overrides)
    cache = Cache(cells[0].config["cache_dir"])
    referenced = {n.ref for c in cells for n in c.plan.nodes.values()}
    result = housekeeping.gc(cache, referenced, args.dry_run)
    verb = "would remove" if args.dry_run else "removed"
    for path, size in result.removed:
        print(f"{verb} {path} ({human(size)})")
    for path in result.busy:
        print(f"kept {path} (a running worker holds it)")
    print(f"{verb} {len(result.removed)} ({human(sum(s for _, s in result.removed))}) of {cache.root}; "
          f"kept {result.kept} referenced by {len(cells)} cells of {' '.join(args.overrides)}")
    return 0


def parser() -> argparse.ArgumentParser:
    top = _Parser(prog="selfd-cache", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = top.add_subparsers(dest="command", required=True, metavar="{du,verify,gc}")
    p = sub.add_parser("du", help="size per stage and in total")
    p.add_argument("options", nargs="*", default=[], metavar="cache_dir=DIR")
    p.set_defaults(fn=du)
    p = sub.add_parser("verify", help="recompute an entry and compare its digest")
    p.add_argument("ref", metavar="STAGE/KEY_PREFIX")
    p.add_argument("options", nargs="*", default=[], metavar="key=value", help="cache_dir=, device=, threads=")
    p.set_defaults(fn=verify)
    p = sub.add_parser("gc", help="remove what a table's cells do not reference")
    p.add_argument("overrides", nargs="+", metavar="OVERRIDE", help="+table=<name> and the sweep's overrides")
    p.add_argument("--dry-run", action="store_true", help="list what would be removed, remove nothing")
    p.set_defaults(fn=gc)
    return top


def command(argv: list[str]) -> int:
    """Run one selfd-cache command line; its exit status (SelfdError for bad input)."""
    args = parser().parse_args(argv)
    return args.fn(args)


def main() -> None:
    run(lambda argv: sys.exit(command(argv)))


if __name__ == "__main__":
    main()
