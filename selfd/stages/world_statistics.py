"""world_statistics: what a blind planner can know from a dataset's driving (issue 27).

Per prepared store (any number of inputs, pooled): the command mix under the label rule
(selfd.core.schema.command_from_waypoints), the speed distribution, the shares stopped, turning
(the plan's heading at its last waypoint 15 degrees or more off the current one: a lane change is
no turn) and with a lead vehicle (selfd/evaluate/strata.py), over labelled frames. Rendered web
clips carry no labels; theirs come from the world's truth (selfd/labelers/truth.py).
Config: {"turn_deg"}. Output: metrics.json {"all": {...}} in percent and m/s, with total_scenes and
<input>_frames (frames with a plan) as the statistics stage counts them.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from selfd.core.io import write_json
from selfd.core.schema import FORWARD, LEFT, RIGHT
from selfd.core.tracks import Horizon
from selfd.data.store import Store
from selfd.evaluate.metrics import path_headings
from selfd.evaluate.strata import MOVING, final_speed, has_lead
from selfd.labelers.truth import frame_truth
from selfd.stages.files import METRICS
from selfd.stages.prepare import open_store
from selfd.stages.registry import StageContext, stage


def driving(store: Store) -> tuple[np.ndarray, np.ndarray, np.ndarray, list, np.ndarray]:
    """(speeds, commands, plans, agents, scene of each frame) of the frames that have a plan."""
    if store.manifest.get("source") == "web":
        truth = frame_truth(store, Horizon(store.horizon))
        rows = np.flatnonzero(truth.complete)
        speeds, commands, plans = truth.speed[rows], truth.command[rows], truth.waypoints[rows]
    else:
        rows = np.flatnonzero(store.labelled)
        speeds, commands, plans = store.speeds[rows], store.commands[rows], store.waypoints[rows]
    return speeds, commands, plans, [store.agents(i) for i in rows], store.index["scene"].to_numpy()[rows]


def driving_statistics(speeds, commands, plans, agents, scenes, turn_deg: float) -> dict[str, float]:
    n = len(speeds)
    share = lambda mask: 100.0 * float(np.mean(mask)) if n else float("nan")  # noqa: E731
    heading = np.array([path_headings(p)[-1] for p in np.asarray(plans, np.float64)])
    stopped = (np.asarray(speeds) < MOVING) & (final_speed(plans) < MOVING)
    stats = {"total_scenes": len(set(scenes)), "forward_share": share(commands == FORWARD),
             "left_share": share(commands == LEFT), "right_share": share(commands == RIGHT),
             "speed_mean": float(np.mean(speeds)), "stopped_share": share(stopped),
             "turning_share": share(np.abs(np.degrees(heading)) >= turn_deg)}
    stats |= {f"speed_p{q}": float(np.percentile(speeds, q)) for q in (10, 50, 90)}
    if any(a is not None for a in agents):
        stats["lead_share"] = share([has_lead(a) for a in agents])
    return stats


@stage("world_statistics", version="1")
def world_statistics_stage(config: dict, inputs: dict[str, Path], out: Path, ctx: StageContext) -> None:
    parts = {name: driving(open_store(path)) for name, path in sorted(inputs.items())}
    speeds, commands, plans, agents, scenes = zip(*parts.values())  # each field over the inputs
    pooled = (*map(np.concatenate, (speeds, commands, plans)), [a for part in agents for a in part],
              np.concatenate(scenes))
    frames = {f"{name}_frames": len(p[0]) for name, p in parts.items()}
    write_json({"all": driving_statistics(*pooled, float(config["turn_deg"])) | frames}, out / METRICS)
