"""Table 5's cells: planners trained in the suite's training town, driven in its testing town.

A row trains on the labelled Town 1 split (the suite's train weathers only): the planner
itself, or with closed_loop.unlabelled set, SelfD's recipe (selfd/sweep/recipes.py) with
that planner as the teacher, pseudo-labelling unlabelled frames of those towns (all four
weathers; one store holding the towns' frames one after the other). The row's model is then
evaluated open loop (ADE / FDE on a labelled Town 2 split in all weathers) and closed loop
(the Town 2 routes); both go under the target `town2`, the closed loop's subsets per weather.
closed_loop.policy=expert drives the world's expert instead (no training: the upper bound);
closed_loop.train_town=town2 trains on the test town's own labelled split (the ceiling).

closed_loop.recovery is the share of recovery scenes (expert noise injection, labelled with
its clean plan; selfd/world/recovery.py) in the labelled Town 1 split and in the unlabelled
frames, which are collected the same way; the open-loop val split stays clean.
closed_loop.labels "centre" labels the recovery scenes with the route's centre line instead of
the driven positions, and closed_loop.points_loss trains the planners' image points against
the labels projected by the suite's camera (selfd/train/losses.py lambda_points): issue 13's
diagnosis, without which the learned planners reach 0 % SR.
"""
from __future__ import annotations

import dataclasses

from selfd.errors import SelfdError
from selfd.evaluate.suites import get_suite, make_routes
from selfd.stages import Node
from selfd.stages.files import RECORDS
from selfd.sweep.build import CellPlan, evaluate_node, train_node
from selfd.sweep.recipes import selfd_student


def suite_node(cfg: dict, towns: list[str], split: str, labelled: bool, weathers: list[str] | None = None) -> Node:
    """The suite_prepare stage of `towns`' split, sized by the profile (samples per town); the
    train and unlabelled splits with closed_loop.recovery's share of recovery scenes."""
    cl, data = cfg["closed_loop"], cfg["data"]
    config = {"suite": cl["suite"], "towns": list(towns), "split": split, "samples": cl["samples"][split],
              "size": list(cfg["profile"]["image_size"]), "labelled": labelled, "weathers": weathers,
              "seed": data["seed"], "encoding": data["encoding"]}
    recovery = float(cl["recovery"] or 0.0) if split != "val" else 0.0
    if not 0.0 <= recovery <= 1.0:
        raise SelfdError(f"closed_loop.recovery must be a share of scenes in [0, 1], got {cl['recovery']}")
    config |= {"recovery": recovery} if recovery else {}  # clean data keeps its stage key
    labels = cl.get("labels") or "driven"  # the recovery scenes' labels (selfd/world/recovery.py)
    config |= {"labels": labels} if recovery and labels != "driven" else {}
    return Node("suite_prepare", config, label=f"render {cl['suite']} {'+'.join(towns)}/{split}")


def suite_train_cfg(cfg: dict) -> dict:
    """cfg as train_node reads it: the suite's training town as the source, whose camera (the
    suite's) the cil baseline projects with."""
    cl = cfg["closed_loop"]
    source = f"{cl['suite']}_{cl['train_town']}"
    train = cfg["train"] | ({"lambda_points": cl["points_loss"]} if cl.get("points_loss") else {})
    train |= {"epochs": cl["epochs"]} if cl.get("epochs") else {}  # Table 5's own; null: the profile's
    return cfg | {"source": source, "data": cfg["data"] | {"datasets": {source: {"camera": cl["suite"]}}},
                  "train": train}


def drive_node(cfg: dict, model: Node | None, weathers: list[str], name: str) -> Node:
    """The closed_loop stage: `model`'s planner, or (None) the world's expert, on the test town."""
    cl = cfg["closed_loop"]
    config = {"suite": cl["suite"], "town": cl["test_town"], "weathers": weathers, "routes": cl["routes"],
              "record": cl["record"], "episode": cl["episode"], "seed": cfg["data"]["seed"]}
    if model is None:  # no checkpoint: the drive key is the same for every seed, computed once
        config |= {"policy": "expert", "size": list(cfg["profile"]["image_size"])}
    inputs = {"checkpoint": model.ref} if model is not None else {}
    return Node("closed_loop", config, inputs, label=f"drive {name} in {cl['test_town']}")


def expert(cfg: dict, name: str, every: list[str]) -> CellPlan:
    """The expert row: no training, no open-loop split; the suite's upper bound."""
    plan = CellPlan()
    drive = plan.add(f"closed_loop.{cfg['closed_loop']['test_town']}", drive_node(cfg, None, every, name))
    plan.metrics[cfg["closed_loop"]["test_town"]] = [drive]
    plan.artifacts.append((drive, RECORDS))
    return plan


def closed_loop(cfg: dict, name: str) -> CellPlan:
    cl, plan, tcfg = cfg["closed_loop"], CellPlan(), suite_train_cfg(cfg)
    train, test, suite = cl["train_town"], cl["test_town"], get_suite(cl["suite"])
    for town in (train, test, *(cl["unlabelled"] or [])):
        suite.town(town)  # one-line errors now rather than in a stage
    if not isinstance(cl["routes"], int) or cl["routes"] < 1:  # beyond NoCrash's 25: more drawn the same way
        raise SelfdError(f"closed_loop.routes must be a whole number >= 1, got {cl['routes']}")
    make_routes(dataclasses.replace(suite, n_routes=cl["routes"]), test)  # one-line error if the town has too few
    every = [suite.weather(w).name for w in cl["weathers"] or [w.name for w in suite.weathers]]
    if cl.get("policy", "planner") not in ("planner", "expert"):
        raise SelfdError(f"closed_loop.policy must be planner or expert, got {cl['policy']!r}")
    if cl.get("policy") == "expert":
        return expert(cfg, name, every)
    source = plan.add(f"suite.{train}.train", suite_node(cfg, [train], "train", labelled=True))
    if cl["unlabelled"]:
        frames = plan.add(f"suite.{'_'.join(cl['unlabelled'])}.unlabelled",  # roles name metrics: no '+'
                          suite_node(cfg, cl["unlabelled"], "unlabelled", labelled=False))
        model = selfd_student(plan, tcfg, source, frames, name)
    else:
        model = plan.add("train", train_node(tcfg, source, f"train {name}"))
    val = plan.add(f"suite.{test}.val", suite_node(cfg, [test], "val", labelled=True,
                                                   weathers=[w.name for w in suite.weathers]))
    evaluate = plan.add(f"evaluate.{test}", evaluate_node(cfg, model.ref, val.ref, f"evaluate {name} on {test}"))
    drive = plan.add(f"closed_loop.{test}", drive_node(cfg, model, every, name))
    plan.metrics[test] = [evaluate, drive]
    plan.artifacts.append((drive, RECORDS))  # a directory: its files
    return plan
