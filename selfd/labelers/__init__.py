"""Pseudo-labelers: what-if (uniform, prior), no-what-if (VO inputs), VO labels and the world's
truth (a ceiling), each a class registered by name in registry.py (docs/ARCHITECTURE.md,
Pseudo-labelers): config.py (LabelerConfig), label.py (`label` and the teacher's labelers),
truth.py, sampling.py. The package imports none of them, so that a sweep can read what a labeler
declares (registry.declared) without loading torch; `get_labeler` imports a built-in's module."""
