"""The planner loss: L = L_plan + lambda * L_quality (paper Eq. 2).

L_plan is the L1 distance between the commanded plan and the ground truth: in the BEV
(metres, mean over K and x/y) for the learned-projection planners, and, as in LBC, in the
image plane for the `cil` baseline (its fixed camera projects the ground-truth waypoints
into the image, clamped to the image bounds; the pixel L1 is divided by the image width so
its scale is comparable to metres). CIL is therefore never told about BEV errors its
camera assumption causes - the effect Table 1 measures.

Quality target (the paper does not define it; our choice): a plan is "good" when its ADE
to the ground truth is below quality_tau metres, target = 1[ADE(pred, GT) < tau], computed
on the detached prediction, so the quality head learns to predict whether the planner is
right without pulling the plan towards being easy to judge. L_quality = BCE with logits.
Only rows with batch["labelled"] count; a batch with none gives a zero (but differentiable) loss.

lambda_points (ours, off by default; issue 13): where the labelled frames' camera is fixed and
known (the closed-loop suite's), the bev_* planners' image points also get CIL's image-plane L1,
as LBC supervises its heatmaps. Without it those points are free latents, and the `forward`
branch learned a near-constant lateral offset that drives off Town 2's curves.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from selfd.errors import SelfdError
from selfd.train.config import LossConfig


def quality_target(pred: torch.Tensor, target: torch.Tensor, tau: float) -> torch.Tensor:
    """1 where the ADE of plans (B, K, 2) to the ground truth is below tau metres, else 0."""
    ade = (pred.detach() - target).norm(dim=-1).mean(-1)
    return (ade < tau).to(pred.dtype)


def plan_l1(net, out: dict, waypoints: torch.Tensor, command: torch.Tensor) -> torch.Tensor:
    """Per-row plan L1 (B,): BEV metres for bev_*, image plane / width for cil."""
    if net.cfg.kind != "cil":
        return (out["waypoints"] - waypoints).abs().mean((1, 2))
    return image_plane_l1(net, out, waypoints, command)


def image_plane_l1(net, out: dict, waypoints: torch.Tensor, command: torch.Tensor) -> torch.Tensor:
    """Per-row L1 (B,) between the commanded image points and the ground truth projected by
    the planner's camera, in pixels / image width."""
    rows = torch.arange(command.shape[0], device=command.device)
    points = out["image_points"][rows, command]
    target = net.camera.ground_to_pixel(waypoints)
    return (points - target).abs().mean((1, 2)) / net.cfg.image_size[0]


def planner_loss(model, out: dict, batch: dict, cfg: LossConfig) -> tuple[torch.Tensor, dict]:
    """(loss, {"loss", "plan_l1", "quality_bce"} as 0-d tensors) over the labelled rows of `batch`."""
    net = getattr(model, "module", model)  # unwrap DistributedDataParallel
    device = out["waypoints"].device
    waypoints = batch["waypoints"].to(device)
    labelled = batch["labelled"].to(device)
    count = labelled.sum().clamp(min=1)
    command = batch["command"].to(device)
    plan = plan_l1(net, out, waypoints, command)
    if cfg.lambda_points and net.cfg.kind != "cil":
        if not hasattr(net, "camera"):
            raise SelfdError("loss lambda_points needs the planner's camera (planner.camera) to project the labels")
        plan = plan + cfg.lambda_points * image_plane_l1(net, out, waypoints, command)
    target = quality_target(out["waypoints"], waypoints, cfg.quality_tau)
    bce = F.binary_cross_entropy_with_logits(out["quality_logit"], target, reduction="none")
    # where(), not a 0/1 weight: an unlabelled row's NaN must not leak into the sum
    plan_loss = torch.where(labelled, plan, 0.0).sum() / count
    quality_loss = torch.where(labelled, bce, 0.0).sum() / count
    loss = plan_loss + cfg.lambda_quality * quality_loss
    # 0-d tensors, not floats: the loop brings them to the host every few steps, not every step
    stats = {"loss": loss.detach(), "plan_l1": plan_loss.detach(), "quality_bce": quality_loss.detach()}
    return loss, stats
