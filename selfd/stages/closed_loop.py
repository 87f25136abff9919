"""closed_loop: a trained planner driving a suite town's routes (NoCrash-style, paper Table 5).

Config: {"suite", "town", "weathers" (names), "routes" (the town's first n fixed routes),
"record" (the first n successful and n failed episodes get an mp4 and a top-down PNG),
"episode" (ClosedLoopConfig fields; "controller": ControllerConfig fields with the gains as
dicts; "traffic": DriverProfile fields), "seed" (the episodes' traffic and noise); with "policy":
"expert" and "size" ([width, height]) the world's expert drives (Table 5's upper bound; batch
1), else input "checkpoint" (a train entry). A planner's episodes drive in one lockstep batch.
Each episode records how it failed and where (closed_loop.FAILURES, SITUATIONS). Output:
metrics.json {"all" | <weather>: {sr, rc, coll_per_10km, km, episodes, outcome counts}},
episodes.json (one row per episode), scenes.json (per route: {"all" | <weather>:
{"<town>-r<NN>": {sr, rc, n episodes}}}, the unit the claims' bootstrap resamples, since a
route's weathers are correlated) and records/ (the recorded mp4s and PNGs and
records.json listing them; failures.png, the first failed episode of each kind from above, and
failures.json listing those episodes).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np

from selfd.core.io import write_json
from selfd.errors import SelfdError
from selfd.evaluate.closed_loop import ClosedLoopConfig, ExpertPolicy, planner_policy
from selfd.evaluate.controller import ControllerConfig, PIDGains
from selfd.evaluate.suites import FAILURE_INDEX, FAILURE_STRIP, get_suite, run_suite
from selfd.stages.files import METRICS, RECORDS, SCENES
from selfd.stages.registry import StageContext, stage
from selfd.stages.train import load_planner
from selfd.world.traffic import DriverProfile

EPISODES = "episodes.json"
WALL_TIMES = ("policy_seconds", "sim_seconds")  # an episode's wall time: not part of its result
_GAINS = ("speed_pid", "steer_pid")


def episode_config(d: dict) -> ClosedLoopConfig:
    values, controller = dict(d), dict(d.get("controller") or {})
    controller |= {k: PIDGains(**controller[k]) for k in _GAINS if k in controller}
    controller |= {"aim": tuple(controller["aim"])} if "aim" in controller else {}
    try:
        return ClosedLoopConfig(**values | {"controller": ControllerConfig(**controller),
                                            "traffic": DriverProfile(**(values.get("traffic") or {}))})
    except TypeError as e:
        raise SelfdError(f"closed_loop episode config: {e}") from None


def route_scenes(rows: list[dict]) -> dict:
    """{"all" | <weather>: {"<town>-r<NN>": {"sr", "rc", "n"}}}: each route's episodes pooled."""
    groups: dict = {}
    for row in rows:
        for subset in ("all", row["weather"]):
            groups.setdefault(subset, {}).setdefault(f"{row['town']}-r{row['route']:02d}", []).append(row)
    return {subset: {scene: {"sr": 100.0 * float(np.mean([r["success"] for r in eps])),
                             "rc": float(np.mean([r["route_completion"] for r in eps])), "n": len(eps)}
                     for scene, eps in scenes.items()}
            for subset, scenes in groups.items()}


def _policy(config: dict, inputs: dict[str, Path], device: str) -> tuple:
    """The episodes' policy and its image size: the expert, or the checkpoint's planner."""
    policy = config.get("policy", "planner")
    if policy == "expert":
        return ExpertPolicy(), tuple(config["size"])
    if policy != "planner" or "checkpoint" not in inputs:
        raise SelfdError(f"closed_loop: policy must be expert or planner (with a checkpoint), got {policy!r}")
    model = load_planner(inputs["checkpoint"])
    return planner_policy(model, device), tuple(model.cfg.image_size)


def results_digest(folder: Path) -> str:
    """The metrics and the episodes without their wall times (the records are only pictures of them)."""
    rows = json.loads((Path(folder) / EPISODES).read_text())
    episodes = [{k: v for k, v in row.items() if k not in WALL_TIMES} for row in rows]
    text = json.dumps([json.loads((Path(folder) / METRICS).read_text()), episodes], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


# 2: lockstep, records/, scenes; 3: steering kp 1.4; 4: failures by kind and situation, stopping, expert
# digest 2: the episodes' wall times left out (verify recomputes them otherwise)
@stage("closed_loop", version="4", digest=results_digest, digest_version="2")
def closed_loop_stage(config: dict, inputs: dict[str, Path], out: Path, ctx: StageContext) -> None:
    policy, size = _policy(config, inputs, ctx.device)
    suite = dataclasses.replace(get_suite(config["suite"]), n_routes=config["routes"])  # its first n routes
    result = run_suite(policy, suite, config["town"], size, tuple(config["weathers"]),
                       episode_config(config["episode"]), out / RECORDS, config["record"], config["seed"])
    relative = ("video", "topdown")
    rows = [row | {k: f"{RECORDS}/{Path(row[k]).name}" for k in relative if row.get(k)} for row in result["rows"]]
    records = [r | {k: Path(r[k]).name for k in relative} for r in result["records"]]
    summary = {k: v for k, v in result.items() if k not in ("by_weather", "rows", "records", "failures")}
    write_json({"all": summary} | result["by_weather"], out / METRICS)
    write_json(rows, out / EPISODES)
    write_json(route_scenes(rows), out / SCENES)
    write_json(records, out / RECORDS / "records.json")
    failures = [{k: v for k, v in f.items() if k != "index"} for f in result["failures"]]
    write_json({"strip": FAILURE_STRIP if (out / RECORDS / FAILURE_STRIP).is_file() else None,
                "episodes": failures}, out / RECORDS / FAILURE_INDEX)
