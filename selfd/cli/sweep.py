"""`selfd-sweep +table=<name>|all [overrides]`: paper tables as sweeps, logged to MLflow.

    selfd-sweep +table=architecture                       # Table 1, laptop profile
    selfd-sweep +table=architecture profile=smoke seeds=3
    selfd-sweep +table=all executor=processes executor.workers=2
    selfd-sweep +table=architecture 'rows=[bev_none,cil_baseline]'
    selfd-sweep +table=architecture data=real data.roots.nuscenes=/data/nuscenes
    selfd-sweep +table=architecture profile=smoke --show-rows   # each cell and its stage keys; runs nothing
    selfd-sweep +table=architecture profile=smoke --cfg job     # each cell's resolved config; runs nothing
    eval "$(selfd-sweep -sc install=bash)"                      # tab completion of groups and keys

One Hydra app, not Hydra multirun (docs/ARCHITECTURE.md, One Hydra app): every cell is composed with the
compose API and the stage graph is scheduled by selfd.sweep itself. Overrides on the command
line apply to every row and win over the table's own. Cells already FINISHED in MLflow are
skipped, so a rerun (or a rerun after a kill) does only what is missing.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

from selfd.cli import base as cli
from selfd.errors import SelfdError

if TYPE_CHECKING:  # Hydra, MLflow and torch load inside main(): Ctrl-C while they load is one line too
    from selfd.sweep.cells import Cell
    from selfd.sweep.run import Settings, SweepResult

_EXPANDED: dict[tuple[str, ...], list[Cell]] = {}  # cells composed before Hydra starts


def config_overrides(argv: list[str]) -> list[str] | None:
    """The config overrides in argv; None when Hydra's own flags (--help, --cfg, ...) are given."""
    from selfd.sweep.config import override_key
    if any(a.startswith("-") for a in argv):
        return None
    return [a for a in argv if override_key(a).split(".")[0] != "hydra"]


def check_table_choice(overrides: list[str]) -> None:
    """`table=x` without the +: the root config has no table, so Hydra would only say "unknown
    option 'table'"; say what to type."""
    from selfd.sweep.config import ConfigError, override_key
    for o in overrides:
        if override_key(o) == "table" and not o.startswith("+"):
            raise ConfigError(f"{o}: a table is added to the config, not set in it: type +{o}")




def show_cells(cells: list[Cell], what: str) -> None:
    """Each cell of the command line: its stage keys (rows) or its resolved config (configs)."""
    for c in cells:
        print(f"# {c.table} {c.run_name} (cell {c.key})")
        if what == "rows":
            print("\n".join(f"  {role}: {node.ref}" for role, node in sorted(c.plan.nodes.items())))
        else:
            cli.print_config(c.config)


def headline(cell: Cell, metrics: dict) -> str:
    """The table's columns x metrics of one cell, e.g. "nuscenes_singapore/all/ade=1.23"."""
    table = cell.config["table"]
    parts = []
    for col in table.get("columns", []):
        target = cell.config["source"] if col["target"] == "source" else col["target"]
        for m in table.get("metrics", []):
            key = f"{target}/{col['subset']}/{m}"
            parts.append(f"{key}={metrics[key]:.4g}" if key in metrics else f"{key}=-")
    return "  ".join(parts)


def summary(result: SweepResult, settings: Settings) -> str:
    n = result.counts
    lines = [(f"{result.cells} cells: {len(result.logged)} logged FINISHED, {result.skipped} skipped "
              f"(already FINISHED), {len(result.failed)} FAILED; {n.stages} stages: {n.computed} computed, "
              f"{n.hits} cache hits; {result.wall_s:.1f} s")]
    if result.ended:
        lines.append(f"  {result.ended} RUNNING run{'' if result.ended == 1 else 's'} of dead sweep processes "
                     "marked KILLED")
    lines += [f"  {c.table} {c.run_name}: {headline(c, m)}" for c, m in result.logged]
    lines += [f"  FAILED {f}" for f in result.failed]
    lines.append(f"MLflow {settings.tracking_uri}: mlflow ui --backend-store-uri {settings.tracking_uri}")
    return "\n".join(lines)


def _task(cfg) -> None:
    """The Hydra app: run the cells the command line chose, print and keep the summary."""
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    from selfd.sweep.cells import expand
    from selfd.sweep.run import Settings, run_sweep
    overrides = list(HydraConfig.get().overrides.task)
    try:
        cells = _EXPANDED.get(tuple(overrides)) or expand(overrides)
        settings = Settings.from_config(OmegaConf.to_container(cfg, resolve=True))
        tables = "+".join(dict.fromkeys(c.table for c in cells))
        result = run_sweep(cells, settings, name=f"{tables} ({cells[0].config['profile']['name']})")
    except SelfdError as e:  # here, not in main(): Hydra would print it as a traceback
        cli.last_line(f"error: {e}", 2)
    text = summary(result, settings)
    print(text)
    (Path(HydraConfig.get().runtime.output_dir) / "summary.txt").write_text(text + "\n")
    if result.failed:
        sys.exit(1)


def command(argv: list[str]) -> None:
    if any(a in cli.HELP for a in argv):  # ours first, then Hydra's groups and config
        print(__doc__.strip() + "\n")
    rows, argv = cli.take(argv, "--show-rows")  # print the cells and run nothing
    configs, argv = cli.take(argv, *cli.CFG_JOB)
    check_table_choice(argv)
    import hydra

    from selfd.sweep.config import CONF_DIR, CONFIG
    overrides = config_overrides(argv)
    if rows or configs or overrides is not None:  # torch loads here, not for --help or a TAB
        from selfd.sweep.cells import expand
        if rows or configs:
            return show_cells(expand(argv), "rows" if rows else "configs")
        cells = _EXPANDED[tuple(overrides)] = expand(overrides)  # config errors in one line, before Hydra's
        from selfd.tracking.tracker import check_database
        check_database(cells[0].config["tracking_uri"])  # a store that cannot work too, before outputs/
    hydra.main(config_path=str(CONF_DIR), config_name=CONFIG, version_base=None)(_task)()


def main() -> None:
    cli.run(command)


if __name__ == "__main__":
    main()
