"""Photometric augmentation applied in-batch on tensors (after the batch reaches the device).

Every sample gets its own random brightness, contrast, saturation, gamma, Gaussian noise
and (optionally) blur, drawn from generators seeded by `seed`, so a step is reproducible
(exact resume) without saving RNG state. Geometry is never touched: the waypoints stay valid.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from selfd.train.config import AugmentConfig

_GRAY = (0.299, 0.587, 0.114)  # ITU-R 601 luma weights
_SEED_MOD = 2**63


def _uniform(g: torch.Generator, n: int, low: float, high: float) -> torch.Tensor:
    return torch.rand(n, generator=g) * (high - low) + low


def _per_sample(v: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """(B,) parameters -> (B, 1, 1, 1) on the images' device, for broadcasting."""
    return v.to(x.device).view(-1, 1, 1, 1)


def _gray(x: torch.Tensor) -> torch.Tensor:
    w = torch.tensor(_GRAY, device=x.device, dtype=x.dtype).view(1, 3, 1, 1)
    return (x * w).sum(1, keepdim=True)


def _blur3(x: torch.Tensor) -> torch.Tensor:
    """Separable 3x3 binomial blur (1 2 1)/4 each way, edges replicated; shifted sums beat conv2d here."""
    p = F.pad(x, (1, 1, 1, 1), mode="replicate")
    h = p[..., :-2] + 2 * p[..., 1:-1] + p[..., 2:]
    return (h[..., :-2, :] + 2 * h[..., 1:-1, :] + h[..., 2:, :]) / 16


def _rig_jitter(x: torch.Tensor, scale: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    """Per-sample zoom by `scale` about the centre and vertical shift by `shift` half-heights."""
    theta = torch.zeros(len(scale), 2, 3)
    theta[:, 0, 0] = theta[:, 1, 1] = 1 / scale
    theta[:, 1, 2] = shift
    grid = F.affine_grid(theta.to(x.device, x.dtype), list(x.shape), align_corners=False)
    return F.grid_sample(x, grid, mode="bilinear", padding_mode="border", align_corners=False)


def _to_float(images: torch.Tensor, gamma: torch.Tensor | None) -> torch.Tensor:
    """uint8 -> float in [0, 1], through a per-sample gamma lookup table (cheaper than pow)."""
    if gamma is None:
        return images.float() / 255.0
    b = images.shape[0]
    lut = (torch.arange(256, dtype=torch.float32) / 255.0)[None, :] ** gamma[:, None]  # (B, 256)
    idx = images.reshape(b, -1).long()
    return torch.gather(lut.to(images.device), 1, idx).view(images.shape)


def photometric(images: torch.Tensor, cfg: AugmentConfig, seed: int) -> torch.Tensor:
    """Jitter uint8 (B, 3, H, W) RGB images; returns uint8 of the same shape and device."""
    if not cfg.enabled or images.numel() == 0:
        return images
    b = images.shape[0]
    # two streams per seed: per-sample scalars on the CPU (B at a time), noise on the device
    g = torch.Generator().manual_seed((2 * seed) % _SEED_MOD)
    gamma = torch.exp(_uniform(g, b, -cfg.gamma, cfg.gamma)) if cfg.gamma > 0 else None
    bright = _uniform(g, b, 1 - cfg.brightness, 1 + cfg.brightness)
    contrast = _uniform(g, b, 1 - cfg.contrast, 1 + cfg.contrast)
    sat = _uniform(g, b, 1 - cfg.saturation, 1 + cfg.saturation)
    x = _to_float(images, gamma)
    if cfg.zoom > 0 or cfg.shift > 0:
        x = _rig_jitter(x, torch.exp(_uniform(g, b, -cfg.zoom, cfg.zoom)), _uniform(g, b, -cfg.shift, cfg.shift))
    # brightness, then contrast about the mean grey, then saturation about each pixel's grey,
    # folded into one affine map: y = br * (c * (s*x + (1-s)*grey - mean) + mean)
    grey = _gray(x)
    mean = grey.mean(dim=(2, 3), keepdim=True)
    s, c, br = (_per_sample(v, x) for v in (sat, contrast, bright))
    x = torch.addcmul(grey * (1 - s), x, s).mul_(br * c).add_(mean * (br * (1 - c)))
    if cfg.blur_prob > 0:
        picked = (torch.rand(b, generator=g) < cfg.blur_prob).nonzero().flatten().to(x.device)
        if picked.numel():
            x = x.index_copy(0, picked, _blur3(x.index_select(0, picked)))
    if cfg.noise_std > 0:
        sigma = _per_sample(_uniform(g, b, 0.0, cfg.noise_std / 255.0), x)
        noise_gen = torch.Generator(device=x.device).manual_seed((2 * seed + 1) % _SEED_MOD)
        x.addcmul_(sigma, torch.randn(x.shape, generator=noise_gen, device=x.device, dtype=x.dtype))
    return x.mul_(255.0).add_(0.5).clamp_(0.0, 255.0).to(torch.uint8)  # +0.5 then truncate: rounding
