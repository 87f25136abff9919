"""The monocular BEV planner (SelfD, Fig. 8 of the paper) and its two baselines.

Image (+ speed) -> LBC image-plane waypoint heatmaps, one set per command branch, then
  cil        : the commanded branch's image points projected to the ground by a fixed camera;
  bev_single : one learned projection (3 FC) shared by all commands;
  bev_multi  : one learned projection per command, selected by the command (SelfD).
Every branch is computed in the same pass; a quality head gives a logit per branch.
"""
from __future__ import annotations

import torch
from torch import nn

from selfd.data.schema import COMMANDS
from selfd.errors import SelfdError
from selfd.models.backbone import BACKBONES, Backbone
from selfd.models.config import KINDS, PlannerConfig
from selfd.models.heads import BranchMLP, GroundCamera, ImagePlaneDecoder

PLAN_UNIT = 10.0  # metres; learned heads work in this unit so their activations stay O(1)


def check_config(cfg: PlannerConfig) -> None:
    if cfg.kind not in KINDS:
        raise SelfdError(f"unknown planner kind {cfg.kind!r}; expected one of {KINDS}")
    if cfg.backbone not in BACKBONES:
        raise SelfdError(f"unknown backbone {cfg.backbone!r}; expected one of {sorted(BACKBONES)}")
    if len(cfg.image_size) != 2 or min(cfg.image_size) < 32:
        raise SelfdError(f"planner image_size must be (W, H), both >= 32; got {cfg.image_size}")
    if cfg.k < 1 or cfg.hidden < 1 or cfg.speed_scale <= 0 or not 0 <= cfg.dropout < 1:
        raise SelfdError(f"planner config out of range: k={cfg.k} hidden={cfg.hidden} "
                         f"speed_scale={cfg.speed_scale} dropout={cfg.dropout}")
    if cfg.kind == "cil":
        cam = cfg.camera
        if cam is None:
            raise SelfdError("planner kind 'cil' needs cfg.camera (its fixed projection)")
        if (cam.width, cam.height) != tuple(cfg.image_size):
            raise SelfdError(f"cil camera is {cam.width}x{cam.height} but image_size is "
                             f"{cfg.image_size[0]}x{cfg.image_size[1]}")


class Planner(nn.Module):
    def __init__(self, cfg: PlannerConfig):
        super().__init__()
        check_config(cfg)
        self.cfg = cfg
        self.branches = len(COMMANDS) if cfg.use_command else 1  # no command: one branch for all
        self.backbone = Backbone(cfg.backbone, cfg.image_size, cfg.pretrained)
        channels = self.backbone.out_channels
        self.decoder = ImagePlaneDecoder(channels, self.branches, cfg.k, cfg.image_size)
        if cfg.camera is not None:  # cil's projection; a bev_* planner's only for the image-point loss
            self.camera = GroundCamera(cfg.camera)
        if cfg.kind != "cil":
            groups = self.branches if cfg.kind == "bev_multi" else 1
            self.projection = BranchMLP(groups, 2 * cfg.k + 1, cfg.hidden, 2 * cfg.k, cfg.dropout)
        self.quality = BranchMLP(self.branches, channels + 1 + 2 * cfg.k, cfg.hidden, 1, cfg.dropout)

    def encode(self, image: torch.Tensor) -> torch.Tensor:
        """Backbone features (B, C, H/32, W/32) of uint8 images (B, 3, H, W)."""
        return self.backbone(image)

    def decode(self, features: torch.Tensor, speed: torch.Tensor, command: torch.Tensor) -> dict:
        """Heads on encoded features; see `forward` for the outputs."""
        b = features.shape[0]
        s = speed.to(features.dtype) / self.cfg.speed_scale
        if not self.cfg.use_speed:
            s = torch.zeros_like(s)
        points = self.decoder(features, s)  # (B, branches, K, 2) pixels
        plans = self.project(points, s)  # (B, branches, K, 2) metres
        pooled = features.mean((2, 3))
        quality = self.quality(torch.cat([tile_branches(pooled, self.branches),
                                          tile_branches(s[:, None], self.branches),
                                          plans.detach().flatten(2) / PLAN_UNIT], -1))[..., 0]
        branch = command if self.cfg.use_command else torch.zeros_like(command)
        rows = torch.arange(b, device=features.device)
        return {"waypoints": plans[rows, branch], "quality_logit": quality[rows, branch],
                "all_waypoints": every_command(plans), "image_points": every_command(points)}

    def project(self, points: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """Image points (B, branches, K, 2) -> BEV plans (B, branches, K, 2) in metres."""
        if self.cfg.kind == "cil":
            return self.camera.pixel_to_ground(points)
        w, h = self.cfg.image_size
        centred = (points - points.new_tensor([(w - 1) / 2, (h - 1) / 2])) / points.new_tensor([w, h])
        x = torch.cat([centred.flatten(2), tile_branches(s[:, None], points.shape[1])], -1)
        return self.projection(x).view(points.shape) * PLAN_UNIT

    def forward(self, image: torch.Tensor, speed: torch.Tensor, command: torch.Tensor) -> dict:
        """image uint8 (B, 3, H, W), speed (B,) m/s, command (B,) 0/1/2 -> dict of
        waypoints (B, K, 2) plan of the command, quality_logit (B,), all_waypoints
        (B, 3, K, 2) every branch, image_points (B, 3, K, 2) in input pixels."""
        return self.decode(self.encode(image), speed, command)

    @torch.no_grad()
    def query(self, image: torch.Tensor, speeds: torch.Tensor, commands: torch.Tensor):
        """What-if queries: S (speed, command) pairs per frame, (B, S) each -> waypoints
        (B, S, K, 2) and quality sigma = sigmoid(logit) (B, S). The backbone runs once per
        frame; the heads run once per query on the frames' batch (one decode of the S-fold
        batch ran 1.7x slower than S of these on a 2-core CPU: benchmarks/bench_labelers.py).
        Call in eval mode."""
        features = self.encode(image)
        outs = [self.decode(features, speeds[:, j], commands[:, j]) for j in range(speeds.shape[1])]
        return (torch.stack([o["waypoints"] for o in outs], 1),
                torch.sigmoid(torch.stack([o["quality_logit"] for o in outs], 1)))


def tile_branches(x: torch.Tensor, branches: int) -> torch.Tensor:
    """(B, D) -> (B, branches, D), a view."""
    return x[:, None].expand(-1, branches, -1)


def every_command(x: torch.Tensor) -> torch.Tensor:
    """(B, branches, ...) -> (B, 3, ...): a single (command-free) branch stands for all."""
    return x.expand(-1, len(COMMANDS), *x.shape[2:])


def build_planner(cfg: PlannerConfig) -> Planner:
    return Planner(cfg)
