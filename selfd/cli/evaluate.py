"""`selfd-evaluate`: one planner on one dataset, ADE, FDE and collision rate per condition subset.

    selfd-evaluate checkpoint=<key> target=nuscenes_singapore
    selfd-evaluate checkpoint=path/to/model.pt target=argoverse profile=smoke out=m.json

checkpoint: a train entry's key in the cache (or its first characters, as printed by
`selfd-train`), or a folder / model.pt with the planner.json written beside it.
target: a dataset (a key of data.datasets), evaluated on its `split` (default val), prepared
through the cache at the profile's size (use the profile the planner was trained at).
Other arguments are conf/ overrides. Prints the metrics JSON, {subset: {ade, fde, coll, n}},
and writes it to out= when given.
"""
from __future__ import annotations

import json
import re
import tempfile
from pathlib import Path

from selfd.cli import base as cli
from selfd.core.input_size import check_input_size
from selfd.errors import SelfdError

OWN = ("checkpoint", "target", "split", "out")


def split_args(argv: list[str]) -> tuple[dict, list[str]]:
    own, overrides = {"split": "val", "out": None}, []
    for a in argv:
        key, sep, value = a.partition("=")
        if sep and key in OWN:
            own[key] = value
        else:
            overrides.append(a)
    for key in ("checkpoint", "target"):
        if not own.get(key):
            raise SelfdError(f"{key}=<...> is required (see selfd-evaluate --help)")
    return own, overrides


def find_checkpoint(text: str, cache) -> Path:
    """The folder of a checkpoint given as a model.pt, a folder or a (prefix of a) train key."""
    path = Path(text).resolve()
    if path.is_file():
        return path.parent
    if path.is_dir():
        return path
    if re.fullmatch(r"[0-9a-f]{4,}", text):
        return cache.find("train", text)
    raise SelfdError(f"checkpoint={text}: no such file or folder, and not a train key")


def check_size(folder: Path, cfg: dict) -> None:
    planner = folder / "planner.json"
    if not planner.is_file():
        raise SelfdError(f"{planner}: missing (a trained planner's folder holds model.pt and planner.json)")
    check_input_size(cfg["profile"]["image_size"], json.loads(planner.read_text())["image_size"],
                     f"{folder} at profile {cfg['profile']['name']}")


def command(argv: list[str]) -> dict | None:
    show_cfg, argv = cli.conf_flags(argv, __doc__)
    from selfd.core.io import write_json
    from selfd.stages import METRICS, Cache
    from selfd.stages.evaluate import evaluate_planner
    from selfd.stages.prepare import open_store
    from selfd.stages.train import load_planner
    from selfd.sweep.options import check_options
    from selfd.sweep.single import evaluate_entry, prepare_target, single_run_config

    own, overrides = split_args(argv)
    cfg, settings = single_run_config(overrides)
    check_options(cfg)
    if show_cfg:
        return cli.print_config(own | cfg)
    cache = Cache(settings.cache_dir)
    folder = find_checkpoint(own["checkpoint"], cache)
    check_size(folder, cfg)
    with tempfile.TemporaryDirectory() as tmp:
        if folder.parent == cache.path("train") and cache.complete(f"train/{folder.name}"):
            result = evaluate_entry(cfg, settings, folder, own["target"], own["split"]) / METRICS
        else:  # a checkpoint outside the cache: evaluated directly, nothing cached
            store = open_store(prepare_target(cfg, settings, own["target"], own["split"]))
            result = write_json(evaluate_planner(load_planner(folder), store, cfg["subsets"], settings.ctx,
                                                 cfg.get("eval_image", "real")),
                                Path(tmp) / METRICS)
        metrics = json.loads(result.read_text())
        if own["out"]:
            write_json(metrics, own["out"])
        print(result.read_text(), end="")
    return metrics


def main() -> None:
    cli.run(command)


if __name__ == "__main__":
    main()
