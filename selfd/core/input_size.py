"""A planner's input size, checked in one place: the frames a stage or command hands a planner
(a store's, a camera's, a profile's) against the W x H it takes, with one error for all of them
(docs/ARCHITECTURE.md, Layers). Duck-typed, so that it needs neither stores nor torch."""
from __future__ import annotations

from selfd.errors import SelfdError


def frame_size(frames) -> tuple[int, int]:
    """(W, H) of `frames`: a Store (or anything with width and height, e.g. a Camera) or a (W, H) pair."""
    if hasattr(frames, "width") and hasattr(frames, "height"):
        return int(frames.width), int(frames.height)
    w, h = frames
    return int(w), int(h)


def input_size(planner) -> tuple[int, int]:
    """(W, H) a planner takes: a Planner (anything with cfg.image_size, the blind control too),
    a PlannerConfig (anything with image_size) or a (W, H) pair (e.g. planner.json's image_size)."""
    cfg = getattr(planner, "cfg", planner)
    w, h = getattr(cfg, "image_size", cfg)
    return int(w), int(h)


def check_input_size(frames, planner, where=None) -> None:
    """Raise the one SelfdError when `frames` are not the size `planner` takes; where: what the
    frames are (default: the store's path)."""
    (fw, fh), (pw, ph) = frame_size(frames), input_size(planner)
    if (fw, fh) != (pw, ph):
        where = where if where is not None else getattr(frames, "path", "frames")
        raise SelfdError(f"{where}: frames are {fw}x{fh} but the planner takes {pw}x{ph}; "
                         "use the profile the planner was trained at (its image_size)")
