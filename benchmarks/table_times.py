"""Wall time of one seed of a table, from the stage log of the sweep that computed it.

    python -m benchmarks.table_times +table=pseudo_labeling seed=1 [cache_dir=...] [other overrides]
    python -m benchmarks.table_times tables=architecture,pseudo_labeling,harsh seeds=5   # the union
    python -m benchmarks.table_times +table=closed_loop seed=1 --record   # ... into reports/performance.md

A table at the laptop profile takes tens of minutes, too long for `make bench`; the sweep's
stage log records each stage's wall seconds as it computed it, so this sums them over the
distinct stages of one seed's cells: what a cold sweep of that seed (local executor, one stage
at a time) spends computing, without the sweep's own few seconds. `tables=a,b,...` sums the
distinct stages of several tables (and `seeds=N` of several seeds), each stage once, as one
sweep of them all would compute them. Stages computed while other
work shared the CPU read slower; the log's `pid` and `time` tell when that was. --record keeps
the line in performance.md's "Table wall times" section (one line per command, the latest).
"""
from __future__ import annotations

import sys
from collections import defaultdict
from pathlib import Path

from selfd.cli.base import run
from selfd.errors import SelfdError
from selfd.stages import Cache
from selfd.sweep.cells import expand
from selfd.sweep.config import Composer

OUT = Path(__file__).resolve().parent.parent / "reports" / "performance.md"


def stage_seconds(overrides: list[str]) -> tuple[dict[str, float], list[str], dict]:
    """(seconds per stage name, labels of stages never computed, the composed top config)."""
    compose = Composer()
    tables = next((o.split("=", 1)[1].split(",") for o in overrides if o.startswith("tables=")), None)
    rest = [o for o in overrides if not o.startswith("tables=")]
    rest += [] if any(o.startswith("seeds=") for o in rest) else ["seeds=1"]
    runs = [[f"+table={t}"] + rest for t in tables] if tables else [rest]
    top = compose(runs[0])
    nodes = {n.ref: n for r in runs for c in expand(r, compose) for n in c.plan.nodes.values()}
    walls = {f"{e['stage']}/{e['key']}": e["wall_s"] for e in Cache(top["cache_dir"]).events()
             if e["event"] == "computed"}
    per_stage, missing = defaultdict(float), []
    for ref, node in nodes.items():
        if ref in walls:
            per_stage[node.stage] += walls[ref]
        else:
            missing.append(node.label)
    return dict(per_stage), missing, top


SECTION = "## Table wall times (stage log, benchmarks/table_times.py)"


def record(line: str, key: str, path: Path = OUT) -> None:
    """Keep `line` (keyed by its command `key`) in performance.md's SECTION, replacing an older one."""
    text = path.read_text() if path.is_file() else ""
    if SECTION not in text:
        text = text.rstrip("\n") + f"\n\n{SECTION}\n\n"
    head, _, rest = text.partition(SECTION)
    lines = [ln for ln in rest.strip("\n").splitlines() if ln and not ln.startswith(f"- `{key}`")]
    path.write_text(f"{head}{SECTION}\n\n" + "".join(f"{ln}\n" for ln in lines + [line]))


def main(argv: list[str]) -> None:
    keep, argv = "--record" in argv, [a for a in argv if a != "--record"]
    per_stage, missing, top = stage_seconds(argv)
    if missing:
        raise SelfdError(f"{len(missing)} stage(s) of this seed have no computed entry in "
                         f"{top['cache_dir']}/stage_log.jsonl (e.g. {missing[0]}): sweep it first")
    total = sum(per_stage.values())
    text = (f"{total / 60:.1f} min of stage wall time "
            f"({', '.join(f'{k} {v / 60:.1f} min' for k, v in sorted(per_stage.items(), key=lambda kv: -kv[1]))})")
    print(f"{' '.join(argv)}: {text}")
    if keep:
        record(f"- `{' '.join(argv)}`: {text}", " ".join(argv))


if __name__ == "__main__":
    run(main)
