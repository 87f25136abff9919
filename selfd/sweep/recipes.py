"""The SelfD recipe and FixMatch as cells (paper Sec. 3.4-3.5; Tables 2, 3, 4/8 and 6).

selfd: teacher = the supervised planner on the source; then per iteration: the labeler
pseudo-labels the unlabelled video's frames with the teacher -> a student pre-trained from
scratch on the pseudo-labels -> fine-tuned on the clean source; the fine-tuned student is
the next iteration's teacher. The row evaluates the last iteration's pre-trained or
fine-tuned student (`selfd.evaluate`). Only the source and the unlabelled video are read:
the targets' frames only ever reach evaluation.
fixmatch: one joint training on the source plus the unlabelled video's frames.
blind: the control that sees no image (selfd/stages/blind.py), fit on the source's labels.
label_error: the labeler's pseudo-labels against the web clips' truth (selfd/stages/label_error.py).
"""
from __future__ import annotations

from selfd.errors import SelfdError
from selfd.labelers.config import labeler_config, odometry_config
from selfd.labelers.registry import declared
from selfd.stages import Node
from selfd.stages.files import FIGURE
from selfd.sweep.build import CellPlan, evaluate_targets, prepare_node, source_node, train_node

STUDENTS = ("pretrained", "finetuned")
# The blind control: the member of the family (selfd/evaluate/blind.py) that scene-grouped 5-fold
# cross-validation on the source's train split finds best, simplest first; `blind_linear` is the
# per-command linear fit alone (the blind row before issue 27), kept as a second row.
BLIND_CANDIDATES = ("poly1", "poly2", "poly3", "knn5", "knn10", "knn20", "knn40", "knn80", "mlp64")
BLIND = {"candidates": list(BLIND_CANDIDATES), "folds": 5, "samples_per_term": 10}
BLIND_LINEAR = BLIND | {"candidates": ["poly1"]}


def label_node(plan: CellPlan, cfg: dict, frames: Node, teacher: Node | None, source: Node, label: str) -> Node:
    """cfg's labeler on `frames`, given what the registered labeler declares it needs
    (selfd/labelers/registry.py): `teacher` when it needs_teacher, `source` when it needs_prior,
    the frames' visual odometry (a node added to the plan) when it needs_vo."""
    labeler = dict(cfg["labeler"]) | {"seed": cfg["seed"]}
    kind = declared(labeler["name"])
    inputs = {"frames": frames.ref}
    if kind.needs_vo:
        vo = Node("odometry", odometry_config(labeler_config(labeler)), {"frames": frames.ref},
                  label=f"visual odometry of {cfg['selfd']['unlabelled']}")
        inputs["vo"] = plan.add("odometry", vo).ref
    if kind.needs_teacher:
        if teacher is None:
            raise SelfdError(f"labeler {kind.name} needs a teacher, and this recipe gives none")
        inputs["teacher"] = teacher.ref
    if kind.needs_prior:
        inputs["prior"] = source.ref
    return Node("label", {"labeler": labeler}, inputs, label=label)


def unlabelled_node(plan: CellPlan, cfg: dict) -> Node:
    name = cfg["selfd"]["unlabelled"]
    return plan.add(f"prepare.{name}.train", prepare_node(cfg, name, "train"))


def selfd_student(plan: CellPlan, cfg: dict, source: Node, frames: Node, name: str) -> Node:
    """The recipe's chain from a teacher trained on `source` through cfg.selfd.iterations rounds
    on `frames`, added to the plan; returns the student cfg.selfd.evaluate names."""
    recipe = cfg["selfd"]
    iterations, student = int(recipe["iterations"]), recipe["evaluate"]
    if iterations < 1 or student not in STUDENTS:
        raise SelfdError(f"selfd.iterations must be >= 1 and selfd.evaluate one of {STUDENTS} "
                         f"(got {iterations}, {student!r})")
    teacher = plan.add("teacher", train_node(cfg, source, f"train teacher ({name})"))
    for i in range(1, iterations + 1):
        labels = plan.add(f"label.{i}", label_node(plan, cfg, frames, teacher, source, f"label {name} iteration {i}"))
        pretrained = plan.add(f"pretrain.{i}", train_node(cfg, {"labels": labels, "frames": frames},
                                                          f"pre-train {name} iteration {i}"))
        teacher = plan.add(f"finetune.{i}", train_node(cfg, source, f"fine-tune {name} iteration {i}",
                                                       init=pretrained))
        plan.metrics[f"label{i}"] = labels
    if declared(cfg["labeler"]["name"]).whatifs:  # the figure shows each frame's what-if plans
        plan.artifacts.append((labels, FIGURE))
    return pretrained if student == "pretrained" else teacher


def selfd(cfg: dict, name: str) -> CellPlan:
    plan = CellPlan()
    source, frames = source_node(plan, cfg), unlabelled_node(plan, cfg)
    return evaluate_targets(plan, cfg, selfd_student(plan, cfg, source, frames, name), name)


def fixmatch(cfg: dict, name: str) -> CellPlan:
    plan = CellPlan()
    source, frames = source_node(plan, cfg), unlabelled_node(plan, cfg)
    extra = {"fixmatch": dict(cfg["fixmatch"]) | {"seed": cfg["seed"]}}
    model = plan.add("train", train_node(cfg, {"data": source, "unlabelled": frames}, f"train {name}",
                                         extra=extra))
    return evaluate_targets(plan, cfg, model, name)


def _blind(cfg: dict, name: str, fit: dict) -> CellPlan:
    plan = CellPlan()
    source = source_node(plan, cfg)
    model = plan.add("blind", Node("blind", fit | {"seed": cfg["seed"]}, {"data": source.ref}, label=f"fit {name}"))
    plan.metrics["blind"] = model  # blind/cv/<candidate>: each member's cross-validated ADE
    plan.artifacts.append((model, "blind.json"))
    return evaluate_targets(plan, cfg, model, name)


def blind(cfg: dict, name: str) -> CellPlan:
    """The strongest blind: the cross-validated member of the family."""
    return _blind(cfg, name, BLIND)


def blind_linear(cfg: dict, name: str) -> CellPlan:
    """The per-command linear fit on speed alone (a weaker blind, for comparison)."""
    return _blind(cfg, name, BLIND_LINEAR)


LABEL_ERROR = {"command_threshold": 2.0, "fov_bins": [60.0, 80.0], "mount_bins": [1.6, 2.1]}  # rig bins: thirds of the web rigs' range


def label_error(cfg: dict, name: str) -> CellPlan:
    """The labeler's labels of the unlabelled web frames against their truth; a what-if labeler's
    by its teacher at each frame's driven speed and command (its labels sit at other queries)."""
    plan = CellPlan()
    source, frames = source_node(plan, cfg), unlabelled_node(plan, cfg)
    kind = declared(cfg["labeler"]["name"])
    teacher = plan.add("teacher", train_node(cfg, source, f"train teacher ({name})")) if kind.needs_teacher else None
    if kind.whatifs:
        inputs = {"frames": frames.ref, "teacher": teacher.ref}
    else:
        labels = plan.add("label.1", label_node(plan, cfg, frames, teacher, source, f"label {name}"))
        inputs = {"frames": frames.ref, "labels": labels.ref}
    node = Node("label_error", LABEL_ERROR, inputs, label=f"label error of {name}")
    plan.metrics[cfg["selfd"]["unlabelled"]] = plan.add("label_error", node)
    return plan
