"""Labelers by name (docs/ARCHITECTURE.md, Pseudo-labelers): each pseudo-labelling method is one
class registered with `@labeler(name)`, as a stage is with `@stage` (selfd/stages/registry.py).

A labeler declares what it needs: a teacher planner (`needs_teacher`), the labelled source set
as a prior (`needs_prior`), visual odometry of the frames' video (`needs_vo`); and whether its
labels hold several queries per frame (`whatifs`: the label stage's figure shows them). The
recipe (selfd/sweep/recipes.py) gives a label node the inputs its labeler declares, and
`label` (label.py) hands the labeler exactly those in a `Given`; neither knows a labeler by name.
To add a labeler: subclass Labeler (or TeacherLabeler in label.py, which asks the teacher for its
queries' plans), decorate it with @labeler("name"), list it in BUILT_IN with what it declares and
add conf/labeler/<name>.yaml. BUILT_IN lets a sweep build its label nodes without importing the
labelers' code (and torch) (docs/ARCHITECTURE.md, Start-up); registering checks the class agrees.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, ClassVar

from selfd.errors import SelfdError

if TYPE_CHECKING:
    import numpy as np
    import pandas as pd

    from selfd.data.store import Store
    from selfd.labelers.config import LabelerConfig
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


@dataclass(frozen=True)
class Declared:
    """What a labeler declares (Labeler's class variables) and the module that registers it."""

    module: str
    needs_teacher: bool = False
    needs_prior: bool = False
    needs_vo: bool = False
    whatifs: bool = False

    @classmethod
    def of(cls, kind: type[Labeler]) -> Declared:
        return cls(kind.__module__, kind.needs_teacher, kind.needs_prior, kind.needs_vo, kind.whatifs)


BUILT_IN: dict[str, Declared] = {
    "whatif_uniform": Declared("selfd.labelers.label", needs_teacher=True, whatifs=True),
    "whatif_prior": Declared("selfd.labelers.label", needs_teacher=True, needs_prior=True, whatifs=True),
    "no_whatif": Declared("selfd.labelers.label", needs_teacher=True, needs_vo=True),
    "vo": Declared("selfd.labelers.label", needs_vo=True),
    "truth": Declared("selfd.labelers.truth"),
}
LABELERS: dict[str, type[Labeler]] = {}


def labeler(name: str) -> Callable[[type[Labeler]], type[Labeler]]:
    """Register a Labeler subclass as labeler `name` (the config's labeler.name)."""
    def register(cls: type[Labeler]) -> type[Labeler]:
        if not (isinstance(cls, type) and issubclass(cls, Labeler)):
            raise SelfdError(f"labeler {name!r}: {cls!r} is not a Labeler subclass")
        old = LABELERS.get(name)
        if old is not None and (old.__module__, old.__qualname__) != (cls.__module__, cls.__qualname__):
            raise SelfdError(f"labeler {name!r} is already registered ({old.__module__}.{old.__qualname__})")
        if name in BUILT_IN and Declared.of(cls) != BUILT_IN[name]:
            raise SelfdError(f"labeler {name!r}: {cls.__module__}.{cls.__qualname__} declares "
                             f"{Declared.of(cls)}, BUILT_IN {BUILT_IN[name]}: make them agree")
        cls.name = name
        LABELERS[name] = cls
        return cls
    return register


def _known(name: str) -> None:
    if name not in BUILT_IN and name not in LABELERS:
        known = ", ".join(dict.fromkeys([*BUILT_IN, *LABELERS]))
        raise SelfdError(f"unknown labeler {name!r}; expected one of {known}")


def declared(name: str) -> Declared:
    """What labeler `name` declares, its module not imported where BUILT_IN lists it."""
    _known(name)
    return BUILT_IN[name] if name in BUILT_IN else Declared.of(LABELERS[name])


def get_labeler(name: str) -> type[Labeler]:
    """The labeler registered as `name` (a built-in one's module imported on first use); an
    unknown name is one SelfdError listing the known ones."""
    _known(name)
    if name not in LABELERS:
        importlib.import_module(BUILT_IN[name].module)
    return LABELERS[name]
