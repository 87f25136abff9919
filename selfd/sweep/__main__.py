"""`python -m selfd.sweep +table=<name>|all [overrides]`: paper tables as sweeps, logged to MLflow.

    python -m selfd.sweep +table=architecture                       # Table 1, laptop profile
    python -m selfd.sweep +table=architecture profile=smoke seeds=3
    python -m selfd.sweep +table=all executor=processes executor.workers=2
    python -m selfd.sweep +table=architecture 'rows=[bev_none,cil_baseline]'
    python -m selfd.sweep +table=architecture data=real data.roots.nuscenes=/data/nuscenes

One Hydra app, not Hydra multirun (DESIGN.md section 12): every cell is composed with the
compose API and the stage graph is scheduled by selfd.sweep itself. Overrides on the command
line apply to every row and win over the table's own. Cells already FINISHED in MLflow are
skipped, so a rerun (or a rerun after a kill) does only what is missing.
"""
from __future__ import annotations

import signal
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf

from selfd.errors import SelfdError
from selfd.sweep.cells import Cell, expand
from selfd.sweep.config import CONF_DIR, CONFIG, override_key
from selfd.sweep.run import Settings, SweepResult, run_sweep

_EXPANDED: dict[tuple[str, ...], list[Cell]] = {}  # cells composed before Hydra starts


def config_overrides(argv: list[str]) -> list[str] | None:
    """The config overrides in argv; None when Hydra's own flags (--help, --cfg, ...) are given."""
    if any(a.startswith("-") for a in argv):
        return None
    return [a for a in argv if override_key(a).split(".")[0] != "hydra"]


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
    lines += [f"  {c.table} {c.run_name}: {headline(c, m)}" for c, m in result.logged]
    lines += [f"  FAILED {f}" for f in result.failed]
    lines.append(f"MLflow {settings.tracking_uri}: mlflow ui --backend-store-uri {settings.tracking_uri}")
    return "\n".join(lines)


def _fail(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


@hydra.main(config_path=str(CONF_DIR), config_name=CONFIG, version_base=None)
def app(cfg) -> None:
    overrides = list(HydraConfig.get().overrides.task)
    try:
        cells = _EXPANDED.get(tuple(overrides)) or expand(overrides)
        settings = Settings.from_config(OmegaConf.to_container(cfg, resolve=True))
        tables = "+".join(dict.fromkeys(c.table for c in cells))
        result = run_sweep(cells, settings, name=f"{tables} ({cells[0].config['profile']['name']})")
    except SelfdError as e:
        _fail(str(e))
    text = summary(result, settings)
    print(text)
    (Path(HydraConfig.get().runtime.output_dir) / "summary.txt").write_text(text + "\n")
    if result.failed:
        sys.exit(1)


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt  # SIGTERM (e.g. a cluster's time limit): end the MLflow runs as KILLED


def main() -> None:
    overrides = config_overrides(sys.argv[1:])
    if overrides is not None:  # config errors as one line, before Hydra reports them its way
        try:
            _EXPANDED[tuple(overrides)] = expand(overrides)
        except SelfdError as e:
            _fail(str(e))
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        app()
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    main()
