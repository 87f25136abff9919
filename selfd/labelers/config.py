"""A labeler's config, and the configs of the stages it sets (label, odometry), importable
without torch: a sweep composes label and odometry nodes from them before anything runs
(docs/ARCHITECTURE.md, Start-up)."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

from selfd.errors import SelfdError
from selfd.labelers.registry import Labeler, get_labeler
from selfd.vo.config import VOConfig


@dataclass
class LabelerConfig:
    name: str = "whatif_uniform"  # a registered labeler (registry.LABELERS)
    queries: int = 10  # S, what-if queries per frame (the paper does not give S)
    v_max: float = 12.0  # m/s, top of the uniform speed range (the sources drive at <= ~12 m/s)
    quality_threshold: float | None = None  # drop labels with sigma below this; None: off
    seed: int = 0
    command_threshold: float = 2.0  # metres, lateral rule for VO commands
    vo: VOConfig = field(default_factory=VOConfig)
    video_root: str | None = None  # the frames' video folder when the store's manifest can't say

    def check(self) -> type[Labeler]:
        """The registered labeler of this config, once the config is one it can use."""
        kind = get_labeler(self.name)
        if self.queries < 1 or not self.v_max > 0:
            raise SelfdError(f"labeler {self.name}: queries must be >= 1 and v_max > 0 "
                             f"(got {self.queries}, {self.v_max})")
        t = self.quality_threshold
        if t is not None and not 0.0 <= t <= 1.0:
            raise SelfdError(f"labeler {self.name}: quality_threshold {t} must be in [0, 1]")
        if t is not None and not kind.needs_teacher:
            raise SelfdError(f"labeler {self.name}: quality_threshold {t} needs a teacher's sigma, "
                             f"and {self.name} labels without a teacher (set quality_threshold=null)")
        kind.check(self)
        return kind


def labeler_config(d: dict) -> LabelerConfig:
    """The LabelerConfig of a config's `labeler` entry (its `vo` entry a VOConfig)."""
    values = dict(d)
    vo = VOConfig(**values.pop("vo", {}))
    return LabelerConfig(**values, vo=vo)


def odometry_config(cfg: LabelerConfig) -> dict:
    """The odometry stage's config from a labeler's (its VO settings, nothing else)."""
    return {"vo": asdict(cfg.vo), "command_threshold": cfg.command_threshold, "video_root": cfg.video_root}
