"""Planners after LBC's image model: CIL baseline, single- and multi-branch BEV planners."""
from selfd.models.planner import KINDS, Planner, PlannerConfig, build_planner

__all__ = ["KINDS", "Planner", "PlannerConfig", "build_planner"]
