"""The visual odometry's settings (selfd/vo/odometry.py), importable without OpenCV: a labeler's
config, hence a sweep's stage keys, resolves them (docs/ARCHITECTURE.md, Start-up)."""
from __future__ import annotations

from dataclasses import dataclass

from selfd.errors import SelfdError


@dataclass(frozen=True)
class VOConfig:
    hfov_deg: float = 65.0  # assumed horizontal field of view of every web camera
    camera_height: float = 1.5  # assumed metres of the camera above the road
    pitch_deg: float = 0.0  # used only where a chunk gives no direction of travel
    step_s: float = 0.1  # seconds between the two frames of a VO pair (rounded to whole frames)
    max_width: int = 640  # wider videos are downscaled for VO
    max_corners: int = 300  # per image half (sky and buildings above, road below)
    min_flow_px: float = 0.2  # flow of 3/4 of the features below this (at 200 px width): standing still
    ransac_px: float = 1.0  # epipolar RANSAC threshold (at 200 px width)
    chunk_s: float = 30.0  # video time over which one pitch is estimated
    smooth_s: float = 0.5  # running median window of the metric step lengths

    def check(self) -> None:
        ok = (10 < self.hfov_deg < 170 and self.camera_height > 0 and self.step_s > 0
              and self.max_width >= 32 and self.chunk_s > 0 and self.smooth_s >= 0)
        if not ok:
            raise SelfdError(f"VO config out of range: {self}")
