"""The (speed, command) queries of "what if" pseudo-labelling (paper Sec. 3.4).

uniform: speed ~ U[0, v_max], command ~ U{left, forward, right}, independently.
prior:   (speed, command) pairs resampled with replacement from the labelled source set, i.e.
         drawn from its empirical joint distribution.
Both draw every frame's S queries at once from one generator, so a seed fixes them all.
"""
from __future__ import annotations

import numpy as np

from selfd.data.schema import COMMANDS
from selfd.data.store import Store
from selfd.errors import SelfdError


def uniform_queries(frames: int, queries: int, v_max: float,
                    rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Speeds float32 and commands int64, both (frames, queries)."""
    if not v_max > 0:
        raise SelfdError(f"what-if labeler: v_max must be > 0 m/s, got {v_max}")
    speeds = rng.uniform(0.0, v_max, (frames, queries)).astype(np.float32)
    commands = rng.integers(0, len(COMMANDS), (frames, queries), dtype=np.int64)
    return speeds, commands


def source_distribution(source: Store) -> tuple[np.ndarray, np.ndarray]:
    """(speeds, commands) of the labelled rows of a source store."""
    rows = source.labelled
    if not rows.any():
        raise SelfdError(f"{source.path}: no labelled samples to take a speed/command prior from")
    return source.speeds[rows].astype(np.float32), source.commands[rows].astype(np.int64)


def prior_queries(frames: int, queries: int, prior: tuple[np.ndarray, np.ndarray],
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Speeds and commands (frames, queries) resampled jointly from prior = (speeds, commands)."""
    speeds, commands = (np.asarray(a) for a in prior)
    if speeds.ndim != 1 or speeds.shape != commands.shape or len(speeds) == 0:
        raise SelfdError(f"what-if prior: need equal-length 1-D speeds and commands, got "
                         f"{speeds.shape} and {commands.shape}")
    pick = rng.integers(0, len(speeds), (frames, queries))
    return speeds[pick].astype(np.float32), commands[pick].astype(np.int64)
