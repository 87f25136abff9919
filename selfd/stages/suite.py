"""suite_prepare: expert driving in closed-loop suite towns, as a prepared store (Table 5's data).

Config: {"suite", "towns" (one or more of the suite's towns), "split" (seeds the scenes: give
the labelled and unlabelled data of a town different splits), "samples" (per town), "size"
(W x H), "labelled", "weathers" (None: the train weathers if labelled, all if not), "seed",
"encoding", "recovery" (optional: the share of recovery scenes, selfd/world/recovery.py;
absent = 0)}. Output: store/ (opens with selfd.stages.prepare.open_store), the towns' samples
one after the other, seen by the suite's camera (selfd.evaluate.suites.suite_samples).
"""
from __future__ import annotations

from pathlib import Path

from tqdm import tqdm

from selfd.data.store import StoreWriter
from selfd.errors import SelfdError
from selfd.evaluate.suites import get_suite, suite_samples
from selfd.stages.prepare import STORE, store_digest
from selfd.stages.registry import StageContext, stage
from selfd.world.recovery import RecoveryNoise


@stage("suite_prepare", version="2", digest=store_digest)  # 2: every other scene starts at rest
def suite_prepare_stage(config: dict, inputs: dict[str, Path], out: Path, ctx: StageContext) -> None:
    suite, size, n = get_suite(config["suite"]), tuple(config["size"]), int(config["samples"])
    if n < 1 or not config["towns"]:
        raise SelfdError(f"suite_prepare: need samples >= 1 and at least one town; got {n}, {config['towns']}")
    weathers = tuple(config["weathers"]) if config["weathers"] else None
    with StoreWriter(out / STORE, source=suite.name, config=config, image_size=size,
                     encoding=config["encoding"]) as writer:
        for town in config["towns"]:
            samples = suite_samples(suite, town, n, size, config["labelled"], config["split"], weathers,
                                    config["seed"], recovery=config.get("recovery", 0.0),
                                    noise=RecoveryNoise(labels=config.get("labels", "driven")))
            for sample in tqdm(samples, total=n, desc=f"render {suite.name}/{town}/{config['split']}",
                               unit="sample", disable=None):
                writer.add(sample)
