"""Typed options: a cell's counts and the options the stages turn into dataclasses, checked
when the cells are expanded, so `seeds=abc` or `train.lr=abc` is one line before any stage
runs or MLflow gets a run (not a TypeError in cells.py or a FAILED cell from a worker)."""
from __future__ import annotations

import dataclasses
import functools
import types
import typing

from selfd.models.config import PlannerConfig
from selfd.sweep.config import ConfigError
from selfd.sweep.schema import GROUPS
from selfd.train.config import FixMatchConfig, LossConfig, TrainConfig

# config section -> the dataclasses its keys are fields of (conf/train holds the loss's too)
SECTIONS = {"train": (TrainConfig, LossConfig), "model": (PlannerConfig,), "fixmatch": (FixMatchConfig,)}
_NAMES = {bool: "true or false", int: "an integer", float: "a number", str: "a string", type(None): "null"}


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def check_counts(cfg: dict) -> None:
    """seeds: how many seeds per cell (>= 1); seed: the first of them (>= 0)."""
    if not _is_int(cfg["seeds"]) or cfg["seeds"] < 1:
        raise ConfigError(f"seeds={cfg['seeds']}: must be a positive integer (seeds per cell)")
    if not _is_int(cfg["seed"]) or cfg["seed"] < 0:
        raise ConfigError(f"seed={cfg['seed']}: must be a non-negative integer (the first seed)")


def _union(hint) -> bool:
    return typing.get_origin(hint) in (typing.Union, types.UnionType)


def fits(value, hint) -> bool:
    """Whether `value` (plain config data) can be the field of type `hint`; types the checks
    here do not know (a Camera) are left to the stage."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if _union(hint):
        return any(fits(value, a) for a in args)
    if origin is typing.Annotated:  # a base type and its bounds or registry (selfd/sweep/schema.py)
        return fits(value, args[0]) and all(c.ok(value) for c in hint.__metadata__)
    if origin is typing.Literal:
        return not isinstance(value, bool) and value in args
    if origin is dict:
        return isinstance(value, dict) and all(fits(v, args[1]) for v in value.values())
    if origin is tuple:
        args = [a for a in args if a is not Ellipsis]
        return isinstance(value, (list, tuple)) and all(fits(v, args[min(i, len(args) - 1)])
                                                        for i, v in enumerate(value))
    if hint is int:
        return _is_int(value)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint in _NAMES:
        return isinstance(value, hint)
    return isinstance(value, dict) if dataclasses.is_dataclass(hint) else True


_PLURALS = {int: "integers", float: "numbers", str: "strings", dict: "mappings"}


def _plural(hint) -> str:
    """"integers >= 1" for a list's or mapping's values."""
    if typing.get_origin(hint) is typing.Annotated:
        return " ".join([_plural(typing.get_args(hint)[0])] + [c.text() for c in hint.__metadata__])
    return _PLURALS.get(hint) or f"({type_name(hint)})"


def type_name(hint) -> str:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if _union(hint):
        return " or ".join(type_name(a) for a in args)
    if origin is typing.Annotated:
        texts = [c.text() for c in hint.__metadata__]
        return " ".join(texts if hint.__metadata__[0].whole else [type_name(args[0]), *texts])
    if origin is typing.Literal:
        return "one of " + ", ".join(map(str, args))
    if origin is tuple:
        return f"a list of {_plural(args[0])}"
    if origin is dict:
        return f"a mapping of names to {_plural(args[1])}"
    return _NAMES.get(hint, getattr(hint, "__name__", str(hint)))


@functools.cache
def _hints(cls) -> dict:
    """A class's field types with their Annotated bounds (read once: every cell is checked)."""
    return typing.get_type_hints(cls, include_extras=True)


def _check(values: dict, cls, prefix: str) -> None:
    hints = _hints(cls)
    for field in dataclasses.fields(cls):
        if field.name not in values:
            continue
        value, hint = values[field.name], hints[field.name]
        key = f"{prefix}.{field.name}" if prefix else field.name
        if not fits(value, hint):
            raise ConfigError(f"{key}={value!r}: expected {type_name(hint)} ({cls.__name__}.{field.name})")
        if dataclasses.is_dataclass(hint) and isinstance(value, dict):
            _check(value, hint, key)


def check_options(cfg: dict) -> None:
    """A resolved config's counts and typed options; ConfigError naming the first bad one."""
    check_counts(cfg)
    for section, cls in GROUPS.items():  # profile first: the groups interpolate its values
        _check(cfg.get(section) or {} if section else cfg, cls, section)
    for section, classes in SECTIONS.items():
        for cls in classes:
            _check(cfg.get(section) or {}, cls, section)
