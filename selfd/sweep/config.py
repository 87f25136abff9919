"""Hydra, in one place: compose conf/ with overrides into plain dicts, with one-line errors.

Only selfd.sweep (and the single-run commands through it) know Hydra; what leaves this module
is plain resolved data. Paths are made absolute against the working directory at compose
time (`${abspath:...}`), so worker processes and jobs never depend on their cwd.
"""
from __future__ import annotations

import copy
import os
import re
import uuid
from contextlib import contextmanager
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException, MissingConfigException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import ConfigAttributeError, ConfigKeyError, OmegaConfBaseException

from selfd.errors import SelfdError

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
CONFIG = "config"
_UID = uuid.uuid4().hex[:8]  # one per process: Hydra resolves the run dir more than once

OmegaConf.register_new_resolver("abspath", lambda p: os.path.abspath(os.path.expanduser(str(p))), replace=True)
OmegaConf.register_new_resolver("selfd_uid", lambda: _UID, replace=True)


class ConfigError(SelfdError):
    """A config that does not compose: unknown table, row, group option or key."""


def group_options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))


def table_names() -> list[str]:
    """Every real table (not `all`, which means all of these)."""
    return [n for n in group_options("table") if n != "all"]


@contextmanager
def hydra_session():
    """Compose inside: reuses the running Hydra app's search path, or starts one on conf/."""
    if GlobalHydra.instance().is_initialized():
        yield
        return
    with initialize_config_dir(str(CONF_DIR), version_base=None, job_name="selfd"):
        yield


def override_key(override: str) -> str:
    """`+table=x` -> "table"; `model.use_speed=false` -> "model.use_speed"."""
    return override.split("=", 1)[0].lstrip("+~")


def merge_overrides(*lists: list[str]) -> list[str]:
    """Concatenate override lists; a later override of the same key replaces an earlier one
    (Hydra refuses two choices of one group)."""
    merged: dict[str, str] = {}
    for overrides in lists:
        for o in overrides:
            merged.pop(override_key(o), None)
            merged[override_key(o)] = o
    return list(merged.values())


def _known_keys(key: str) -> str:
    base = OmegaConf.to_container(compose(CONFIG), resolve=False)
    parent, node = "", base
    for part in key.split(".")[:-1]:
        if not isinstance(node, dict) or part not in node:
            break
        parent, node = f"{parent}.{part}".lstrip("."), node[part]
    keys = ", ".join(sorted(k for k in node if k != "hydra")) if isinstance(node, dict) else "none"
    return f"known keys{' under ' + repr(parent) if parent else ''}: {keys}"


def _one_line(exc: Exception) -> str:
    if isinstance(exc, MissingConfigException) and exc.missing_cfg_file and exc.options is not None:
        group, _, name = exc.missing_cfg_file.rpartition("/")
        return f"unknown {group or 'config'} {name!r}; known: {', '.join(exc.options)}"
    first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
    unknown = re.match(r"Could not override '([^']+)'", first)
    if unknown:
        return f"unknown option {unknown.group(1)!r}; {_known_keys(unknown.group(1))}"
    full_key = getattr(exc, "full_key", None)
    return f"{first} (at {full_key})" if full_key else first


def parse_overrides(argv: list[str]) -> list[tuple[str, object, str]]:
    """`key=value` arguments in Hydra's override grammar, for the commands whose options are a
    dataclass (selfd/cli/base.py): (key, plain value, the text after `=`); ConfigError in one line."""
    bad = next((a for a in argv if "=" not in a), None)
    if bad is not None:
        raise ConfigError(f"argument {bad!r}: expected key=value")
    try:
        parsed = OverridesParser.create().parse_overrides(list(argv))
    except HydraException as e:
        raise ConfigError(_one_line(e)) from None
    for o, text in zip(parsed, argv):
        if o.is_sweep_override():
            raise ConfigError(f"{text}: one value per option (a list is written [a,b])")
    return [(o.key_or_group, o.value(), text.split("=", 1)[1]) for o, text in zip(parsed, argv)]


def compose_config(overrides: list[str]) -> dict:
    """conf/config.yaml with `overrides`, resolved to plain data; ConfigError in one line."""
    return Composer()(overrides)


def _is_group_choice(override: str) -> bool:
    key = override_key(override)
    return "." not in key and (CONF_DIR / key).is_dir()


def group_choices(overrides: list[str]) -> tuple[str, ...]:
    """The config-group choices among `overrides` (model=cil, +table=x), sorted: what decides
    Hydra's defaults tree, so override lists with the same choices share one composition."""
    return tuple(sorted(o for o in overrides if _is_group_choice(o)))


# Group choices -> their composition on conf/, shared by every Composer of the process that
# composes outside a running Hydra app: conf/ is read once per process (a sweep expands its cells
# once; tests and --show-rows expand many times).
_CONF_BASES: dict[tuple[str, ...], DictConfig] = {}


class Composer:
    """compose_config for many cells: override lists with the same config-group choices share
    one Hydra composition, and their plain `key=value` overrides are applied to a copy of it the
    way Hydra applies them (after composing, OmegaConf.update with merge). Hydra's defaults
    tree is the slow part of a composition (~0.1-0.3 s), and a table's rows and seeds mostly
    differ in values only."""

    def __init__(self):
        self._bases: dict[tuple[str, ...], DictConfig] = {}

    def __call__(self, overrides: list[str]) -> dict:
        if not GlobalHydra.instance().is_initialized():  # our own session on conf/: its bases are shared
            self._bases = _CONF_BASES
        with hydra_session():
            try:
                return OmegaConf.to_container(self._compose(list(overrides)), resolve=True)
            except (HydraException, OmegaConfBaseException, ValueError) as e:
                raise ConfigError(_one_line(e)) from None

    def _compose(self, overrides: list[str]) -> DictConfig:
        groups = group_choices(overrides)
        values = OverridesParser.create().parse_overrides([o for o in overrides if not _is_group_choice(o)])
        if any(v.is_add() or v.is_force_add() or v.is_delete() for v in values):
            return compose(CONFIG, overrides=overrides)  # rare: let Hydra handle +key / ~key
        if groups not in self._bases:
            self._bases[groups] = compose(CONFIG, overrides=list(groups))
        cfg = copy.deepcopy(self._bases[groups])
        for v in values:
            try:
                OmegaConf.update(cfg, v.key_or_group, v.value(), merge=True)
            except (ConfigAttributeError, ConfigKeyError):
                raise ConfigError(f"unknown option {v.key_or_group!r}; {_known_keys(v.key_or_group)}") from None
        return cfg
