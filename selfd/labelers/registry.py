"""Labelers by name (docs/ARCHITECTURE.md, Pseudo-labelers): each pseudo-labelling method is one
class registered with `@labeler(name)`, as a stage is with `@stage` (selfd/stages/registry.py).

A labeler declares what it needs: a teacher planner (`needs_teacher`), the labelled source set
as a prior (`needs_prior`), visual odometry of the frames' video (`needs_vo`); and whether its
labels hold several queries per frame (`whatifs`: the label stage's figure shows them). The
recipe (selfd/sweep/recipes.py) gives a label node the inputs its labeler declares, and
`label` (label.py) hands the labeler exactly those in a `Given`; neither knows a labeler by name.
To add a labeler: subclass Labeler (or TeacherLabeler in label.py, which asks the teacher for its
queries' plans), decorate it with @labeler("name"), import its module from selfd/labelers/__init__.py
and add conf/labeler/<name>.yaml.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, ClassVar

from selfd.errors import SelfdError

if TYPE_CHECKING:
    import numpy as np
    import pandas as pd

    from selfd.data.store import Store
    from selfd.labelers.label import LabelerConfig
    from selfd.vo.frames import FrameEstimates


@dataclass(frozen=True)
class Given:
    """What `label` hands a labeler: each input it declared it needs (None when it did not), and
    how to run the teacher."""

    teacher: object | None = None  # a Planner (needs_teacher), already checked against the frames
    prior: tuple[np.ndarray, np.ndarray] | None = None  # the labelled source's (speeds, commands) (needs_prior)
    vo: FrameEstimates | None = None  # VO speed, command and trajectory of every frame (needs_vo)
    batch_size: int = 64
    device: str = "cpu"


class Labeler:
    """One pseudo-labelling method: its declared needs, its config checks and its labelling."""

    name: ClassVar[str] = ""  # set by @labeler
    needs_teacher: ClassVar[bool] = False  # a teacher planner labels (its sigma feeds the quality filter)
    needs_prior: ClassVar[bool] = False  # the labelled source set, as its (speed, command) distribution
    needs_vo: ClassVar[bool] = False  # visual odometry of the frames' video
    whatifs: ClassVar[bool] = False  # several (speed, command) queries per frame: Fig. 3 shows them

    def __init__(self, cfg: LabelerConfig):
        self.cfg = cfg

    @classmethod
    def check(cls, cfg: LabelerConfig) -> None:
        """Raise a SelfdError on a config this labeler cannot use (LabelerConfig.check has checked
        the fields every labeler shares)."""

    def label(self, frames: Store, given: Given, counts: dict) -> pd.DataFrame:
        """The label table of `frames` (selfd.data.pseudo.label_table); counts: add the frames
        it dropped, by reason."""
        raise NotImplementedError


LABELERS: dict[str, type[Labeler]] = {}


def labeler(name: str) -> Callable[[type[Labeler]], type[Labeler]]:
    """Register a Labeler subclass as labeler `name` (the config's labeler.name)."""
    def register(cls: type[Labeler]) -> type[Labeler]:
        if not (isinstance(cls, type) and issubclass(cls, Labeler)):
            raise SelfdError(f"labeler {name!r}: {cls!r} is not a Labeler subclass")
        old = LABELERS.get(name)
        if old is not None and (old.__module__, old.__qualname__) != (cls.__module__, cls.__qualname__):
            raise SelfdError(f"labeler {name!r} is already registered ({old.__module__}.{old.__qualname__})")
        cls.name = name
        LABELERS[name] = cls
        return cls
    return register


def get_labeler(name: str) -> type[Labeler]:
    """The labeler registered as `name`; an unknown name is one SelfdError listing the known ones."""
    if name not in LABELERS:
        raise SelfdError(f"unknown labeler {name!r}; expected one of {', '.join(LABELERS)}")
    return LABELERS[name]
