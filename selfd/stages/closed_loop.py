"""closed_loop: a trained planner driving a suite town's routes (NoCrash-style, paper Table 5).

Config: {"suite", "town", "weathers" (names), "routes" (the town's first n fixed routes),
"record" (routes 0..record-1 get an mp4 and a top-down PNG), "episode" (ClosedLoopConfig
fields; "controller": ControllerConfig fields with the gains as dicts; "traffic":
DriverProfile fields), "seed" (the episodes' traffic and noise)}. Input: "checkpoint" (a
train entry). Output: metrics.json {"all" | <weather>: {sr, rc, coll_per_10km, km, episodes,
outcome counts}}, episodes.json (one row per episode) and the recorded artefacts.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

from selfd.errors import SelfdError
from selfd.evaluate.closed_loop import ClosedLoopConfig, planner_policy
from selfd.evaluate.controller import ControllerConfig, PIDGains
from selfd.evaluate.metrics import write_json
from selfd.evaluate.suites import get_suite, run_suite
from selfd.stages.evaluate import METRICS
from selfd.stages.registry import StageContext, outputs_digest, stage
from selfd.stages.train import load_planner
from selfd.world.traffic import DriverProfile

EPISODES = "episodes.json"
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


def recorded(config: dict) -> list[str]:
    """The artefact files run_suite records: routes 0..record-1, each in the weather of its index."""
    weathers, n = config["weathers"], min(config["record"], config["routes"])
    names = [f"{config['town']}_r{r:02d}_{weathers[r % len(weathers)]}" for r in range(n)]
    return [f"{name}{ext}" for name in names for ext in (".mp4", "_topdown.png")]


@stage("closed_loop", version="1", digest=outputs_digest(METRICS, EPISODES))  # videos are records
def closed_loop_stage(config: dict, inputs: dict[str, Path], out: Path, ctx: StageContext) -> None:
    model = load_planner(inputs["checkpoint"])
    suite = dataclasses.replace(get_suite(config["suite"]), n_routes=config["routes"])  # its first n routes
    result = run_suite(planner_policy(model, ctx.device), suite,
                       config["town"], tuple(model.cfg.image_size), tuple(config["weathers"]),
                       episode_config(config["episode"]), out, config["record"], config["seed"])
    rows = [row | {k: Path(row[k]).name for k in ("video", "topdown") if row[k]} for row in result["rows"]]
    written = [row[k] for row in rows for k in ("video", "topdown") if row[k]]
    if written != recorded(config):
        raise SelfdError(f"closed_loop: recorded {written}, expected {recorded(config)}")
    summary = {k: v for k, v in result.items() if k not in ("by_weather", "rows")}
    write_json({"all": summary} | result["by_weather"], out / METRICS)
    write_json(rows, out / EPISODES)
