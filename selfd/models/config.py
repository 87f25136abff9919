"""The planner's config (conf/model): a plain dataclass without torch, so a command checks its
options against it (selfd/sweep/options.py) before it loads torch; the planner is planner.py."""
from __future__ import annotations

from dataclasses import dataclass

from selfd.core.camera import Camera
from selfd.core.schema import K

KINDS = ("cil", "bev_single", "bev_multi")


@dataclass
class PlannerConfig:
    """kind: one of KINDS. image_size: (W, H) of the input images. pretrained: path to an
    ImageNet state_dict of the backbone (never downloaded). camera: the fixed projection of
    `cil`; for bev_* the frames' camera that the image-point loss projects labels with
    (selfd.train.losses lambda_points), never used to predict. The speed input is speed / speed_scale (m/s)."""

    kind: str = "bev_multi"
    backbone: str = "resnet34"
    use_speed: bool = True
    use_command: bool = True
    k: int = K
    image_size: tuple[int, int] = (384, 160)
    hidden: int = 256
    dropout: float = 0.25
    pretrained: str | None = None
    camera: Camera | None = None
    speed_scale: float = 10.0
