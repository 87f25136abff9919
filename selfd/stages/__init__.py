"""Pipeline stages and their content-addressed cache (docs/ARCHITECTURE.md, Stages and the cache).

Adding a stage is a function decorated with `@stage(name, version)` in its own module, listed
with its version in versions.py; `get_stage` imports a stage's module on first use, so importing
this package loads no stage code (and no torch).
"""
from selfd.stages.cache import LOG, MANIFEST, Cache
from selfd.stages.files import METRICS
from selfd.stages.registry import STAGES, Node, Stage, StageContext, get_stage, stage, stage_names

__all__ = ["LOG", "MANIFEST", "METRICS", "STAGES", "Cache", "Node", "Stage", "StageContext",
           "get_stage", "stage", "stage_names"]
