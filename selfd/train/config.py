"""The training configs the stages build from a cell's config (conf/train, conf/config.yaml's
fixmatch): plain dataclasses without torch, so a command checks its options against them
(selfd/sweep/options.py) before it loads torch. Their behaviour lives beside them:
augment.py, losses.py, loop.py, fixmatch.py.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from selfd.errors import SelfdError


@dataclass
class AugmentConfig:
    """Magnitudes of the per-sample photometric jitter; 0 switches an operation off.

    brightness/contrast/saturation: factor ~ U[1 - m, 1 + m]. gamma: exponent ~ exp(U[-m, m]).
    noise_std: sigma ~ U[0, noise_std] in 0..255 units. blur_prob: chance of a 3x3 Gaussian blur.
    zoom / shift (rig jitter, ours, not the paper's): scale ~ exp(U[-zoom, zoom]) about the image
    centre (a focal length change) and a vertical shift ~ U[-shift, shift] × half the height (a
    pitch or mount change), edges replicated; the plan in metres stays the label.
    """

    enabled: bool = True
    brightness: float = 0.3
    contrast: float = 0.3
    saturation: float = 0.3
    gamma: float = 0.2
    noise_std: float = 4.0
    blur_prob: float = 0.0
    zoom: float = 0.0
    shift: float = 0.0


@dataclass
class LossConfig:
    lambda_quality: float = 0.1
    quality_tau: float = 1.0  # metres
    lambda_points: float = 0.0  # weight of the image-plane L1 of a bev_* planner's points (needs its camera)


@dataclass
class TrainConfig:
    epochs: int = 10
    batch_size: int = 32  # global: split over torchrun processes
    lr: float = 1e-3
    weight_decay: float = 0.0
    num_workers: int = 0
    seed: int = 0
    device: str = "auto"  # "cpu" | "cuda" | "auto"
    amp: bool = False  # bf16 autocast; CUDA only, ignored on the CPU
    channels_last: bool = False
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    checkpoint_every_steps: int | None = None  # last.pt is also written after every epoch
    max_steps: int | None = None
    grad_clip: float | None = None  # max global grad norm
    deterministic: bool = False  # torch.use_deterministic_algorithms (warn only) + no cudnn autotune
    ddp_find_unused: bool = False  # DDP: set for models with parameters some steps leave unused
    fused_adam: bool = True  # one Adam kernel over all parameters: the same update up to rounding
    log_every: int = 16  # steps between host syncs: metrics reach the host, the loss is checked finite
    lr_schedule: str = "constant"  # or "cosine": decay to 0 over the run's steps (not in the paper)


def strong_augment() -> AugmentConfig:
    return AugmentConfig(brightness=0.6, contrast=0.6, saturation=0.6, gamma=0.4, noise_std=12.0, blur_prob=0.5)


@dataclass
class FixMatchConfig:
    ratio: float = 1.0  # web frames per labelled source row (FixMatch's mu)
    threshold: float = 0.9  # weak-view sigmoid(quality) above which the plan becomes a target
    weight: float = 1.0  # lambda_u, weight of the unsupervised term
    v_max: float = 12.0  # m/s, the web rows' query speeds ~ U[0, v_max]
    seed: int = 0  # the web slots' order and queries
    strong: AugmentConfig = field(default_factory=strong_augment)
    supervised: LossConfig = field(default_factory=LossConfig)

    def check(self) -> None:
        if not (self.ratio > 0 and 0 <= self.threshold <= 1 and self.weight >= 0 and self.v_max > 0):
            raise SelfdError(f"fixmatch config out of range: ratio={self.ratio} threshold={self.threshold} "
                             f"weight={self.weight} v_max={self.v_max}")
