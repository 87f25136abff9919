"""Pseudo-labelers: what-if (uniform, prior), no-what-if (VO inputs), VO labels
(docs/ARCHITECTURE.md, Pseudo-labelers)."""
from selfd.labelers.label import LABELERS, LabelerConfig, label, quality_filter, teacher_labels
from selfd.labelers.sampling import prior_queries, source_distribution, uniform_queries

__all__ = ["LABELERS", "LabelerConfig", "label", "prior_queries", "quality_filter", "source_distribution",
           "teacher_labels", "uniform_queries"]
