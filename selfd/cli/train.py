"""`selfd-train`: train one planner through the sweeps' stages and cache (no table, no MLflow).

    selfd-train source=nuscenes_boston model=bev_multi
    selfd-train source=nuscenes_boston model=cil profile=smoke seed=1 train.epochs=3

`source=<dataset>` is the training dataset (a key of data.datasets), as in the sweep; any other
conf/ override works as in `selfd-sweep`. The same settings as a table row give the same cache
entry, so either reuses the other's model. Prints the checkpoint's path and its stage key,
which `selfd-evaluate checkpoint=<key>` accepts.
"""
from __future__ import annotations

from pathlib import Path

from selfd.cli import base as cli


def command(argv: list[str]) -> Path | None:
    show_cfg, argv = cli.conf_flags(argv, __doc__)
    from selfd.sweep.options import check_options
    from selfd.sweep.single import single_run_config, train_one  # Hydra and torch load after --help
    cfg, settings = single_run_config(argv)
    check_options(cfg)  # train.lr=abc in one line, before anything is prepared
    if show_cfg:
        return cli.print_config(cfg)
    folder = train_one(cfg, settings)
    print(f"checkpoint: {folder / 'model.pt'}")
    print(f"key: {folder.name}")
    return folder


def main() -> None:
    cli.run(command)


if __name__ == "__main__":
    main()
