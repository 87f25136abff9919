"""Planner parts after the backbone: LBC's image-plane decoder, batched per-command MLPs
(learned image-to-BEV projection, quality head) and the fixed pinhole projection of CIL."""
from __future__ import annotations

import math

import torch
from torch import nn

from selfd.core.camera import Camera

SPEED_CHANNELS = 128  # LBC tiles the speed over 128 feature channels
DECONV_CHANNELS = (256, 128, 64)  # LBC's three deconvolution widths
MAX_GROUND_RANGE = 60.0  # metres; rays at/above the horizon are clamped to this range


def spatial_softmax(logits: torch.Tensor, image_size: tuple[int, int]) -> torch.Tensor:
    """Heatmap logits (B, N, h, w) -> expected (u, v) (B, N, 2) in pixels of a W x H image.

    Heatmap cell (i, j) stands for the centre of the image patch it covers, so a one-hot
    heatmap at the image's own resolution returns exactly that pixel.
    """
    b, n, h, w = logits.shape
    width, height = image_size
    p = torch.softmax(logits.float().flatten(2), -1).view(b, n, h, w)  # fp32: sub-pixel precision
    us = (torch.arange(w, device=logits.device, dtype=p.dtype) + 0.5) * (width / w) - 0.5
    vs = (torch.arange(h, device=logits.device, dtype=p.dtype) + 0.5) * (height / h) - 0.5
    return torch.stack([(p.sum(2) * us).sum(-1), (p.sum(3) * vs).sum(-1)], -1)


class ImagePlaneDecoder(nn.Module):
    """Stride-32 features + tiled speed -> 3 x (BN, ConvTranspose k3 s2, ReLU) -> 1x1 conv
    heatmaps, one set of K per branch -> spatial softmax -> image points (B, branches, K, 2)."""

    def __init__(self, in_channels: int, branches: int, k: int, image_size: tuple[int, int]):
        super().__init__()
        layers, c = [], in_channels + SPEED_CHANNELS
        for out in DECONV_CHANNELS:
            deconv = nn.ConvTranspose2d(c, out, 3, stride=2, padding=1, output_padding=1)  # exact 2x
            layers += [nn.BatchNorm2d(c), deconv, nn.ReLU(True)]
            c = out
        self.deconv = nn.Sequential(*layers)
        self.heatmaps = nn.Conv2d(c, branches * k, 1)
        self.branches, self.k, self.image_size = branches, k, tuple(image_size)

    def forward(self, features: torch.Tensor, speed: torch.Tensor) -> torch.Tensor:
        b, _, h, w = features.shape
        tiled = speed.to(features.dtype).view(b, 1, 1, 1).expand(b, SPEED_CHANNELS, h, w)
        logits = self.heatmaps(self.deconv(torch.cat([features, tiled], 1)))
        points = spatial_softmax(logits, self.image_size)
        return points.view(b, self.branches, self.k, 2)


class BranchMLP(nn.Module):
    """3 FC layers (first two ReLU + Dropout) for every branch of a (B, branches, D) input.

    groups=1 shares one MLP across the branches; groups=branches gives each its own MLP.
    All branches run in one batched matmul, so every command is computed in the same pass.
    """

    def __init__(self, groups: int, d_in: int, hidden: int, d_out: int, dropout: float):
        super().__init__()
        dims = [d_in, hidden, hidden, d_out]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for a, b in zip(dims[:-1], dims[1:]):
            bound = 1 / math.sqrt(a)  # nn.Linear's default initialisation range
            self.weights.append(nn.Parameter(torch.empty(groups, a, b).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(groups, 1, b).uniform_(-bound, bound)))
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x.transpose(0, 1)  # (branches, B, D): matmul broadcasts a single group
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = x @ w + b
            if i < len(self.weights) - 1:
                x = self.dropout(torch.relu(x))
        return x.transpose(0, 1)


class GroundCamera(nn.Module):
    """Differentiable torch version of Camera's pinhole model on flat ground (CIL's fixed
    perspective transform): image pixels <-> ego-frame ground (x, y)."""

    def __init__(self, camera: Camera, max_range: float = MAX_GROUND_RANGE):
        super().__init__()
        self.register_buffer("axes", torch.tensor(camera.axes, dtype=torch.float32), persistent=False)
        self.register_buffer("position", torch.tensor(camera.position, dtype=torch.float32),
                             persistent=False)
        self.fx, self.cx, self.cy = float(camera.fx), float(camera.cx), float(camera.cy)
        self.width, self.height, self.max_range = camera.width, camera.height, max_range

    def pixel_to_ground(self, uv: torch.Tensor) -> torch.Tensor:
        """Pixels (..., 2) -> ground (x, y) (..., 2); rays at/above the horizon or meeting
        the ground beyond max_range stop at max_range from the camera, in the ray's heading."""
        with torch.autocast(uv.device.type, enabled=False):  # metres need fp32, not bf16
            return self._pixel_to_ground(at_least_fp32(uv))

    def _pixel_to_ground(self, uv: torch.Tensor) -> torch.Tensor:
        a = torch.stack([torch.ones_like(uv[..., 0]), (uv[..., 0] - self.cx) / self.fx,
                         (uv[..., 1] - self.cy) / self.fx], -1)
        ray = a @ self.axes.to(a.dtype)
        position = self.position.to(a.dtype)
        t = position[2] / (-ray[..., 2]).clamp(min=1e-6)
        xy = ray[..., :2] * t[..., None]
        scale = (self.max_range / xy.norm(dim=-1, keepdim=True).clamp(min=1e-6)).clamp(max=1.0)
        return position[:2] + xy * scale

    def ground_to_pixel(self, xy: torch.Tensor) -> torch.Tensor:
        """Ground (x, y) (..., 2) -> pixels (..., 2) clamped to the image bounds; points
        behind the camera land on the image border they are nearest to (bottom row)."""
        with torch.autocast(xy.device.type, enabled=False):
            return self._ground_to_pixel(at_least_fp32(xy))

    def _ground_to_pixel(self, xy: torch.Tensor) -> torch.Tensor:
        p = torch.cat([xy, torch.zeros_like(xy[..., :1])], -1) - self.position.to(xy.dtype)
        d = p @ self.axes.to(xy.dtype).T
        depth = d[..., 0].clamp(min=1e-2)
        u = (self.fx * d[..., 1] / depth + self.cx).clamp(0, self.width - 1)
        v = (self.fx * d[..., 2] / depth + self.cy).clamp(0, self.height - 1)
        return torch.stack([u, v], -1)


def at_least_fp32(x: torch.Tensor) -> torch.Tensor:
    return x.to(torch.promote_types(x.dtype, torch.float32))
