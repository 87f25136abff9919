"""Planners after LBC's image model: CIL baseline, single- and multi-branch BEV planners.

Their config (config.py) imports without torch; the planner itself loads on first use, so a
command checks a model option before it loads torch."""
from selfd.models.config import KINDS, PlannerConfig

__all__ = ["KINDS", "Planner", "PlannerConfig", "build_planner"]


def __getattr__(name: str):
    if name in ("Planner", "build_planner"):
        from selfd.models import planner
        return getattr(planner, name)
    raise AttributeError(f"module 'selfd.models' has no attribute {name!r}")
