"""Turning a resolved cell config into MLflow params and tags (plain Python, no MLflow import).

MLflow params are immutable strings: keys of at most 250 characters drawn from letters, digits
and `_ - . / : space`, values of at most 6000 characters. Nested configs become dotted keys.
"""
from __future__ import annotations

import dataclasses
import functools
import json
import re
import shlex
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from selfd.errors import SelfdError

MAX_KEY = 250
MAX_PARAM_VALUE = 6000
MAX_TAG_VALUE = 8000
_BAD_KEY_CHARS = re.compile(r"[^\w.\-/: ]")
_COMMIT = re.compile(r"[0-9a-f]{40}(?:[0-9a-f]{24})?")  # SHA-1, or a SHA-256 repository


def _text(value) -> str:
    """A param/tag value as text: sequences and mappings as JSON (stable), the rest via str()."""
    if isinstance(value, Mapping):
        return json.dumps(dict(value), sort_keys=True, default=str)
    if isinstance(value, Sequence) and not isinstance(value, (str, bytes)):
        return json.dumps(list(value), sort_keys=True, default=str)
    return str(value)


def clip(text: str, limit: int) -> str:
    """`text` cut to `limit` characters, saying so at the end (MLflow refuses longer values)."""
    if len(text) <= limit:
        return text
    marker = f"...[truncated, {len(text)} chars]"
    return text[: limit - len(marker)] + marker


def clean_key(key: str) -> str:
    """A key MLflow accepts: characters it refuses become `_`; too long is an error."""
    key = _BAD_KEY_CHARS.sub("_", str(key))
    if not key or len(key) > MAX_KEY:
        raise SelfdError(f"tracking key {key[:60]!r}...: must be 1 to {MAX_KEY} characters")
    return key


def flatten_params(config, prefix: str = "") -> dict[str, str]:
    """{"a": {"b": 1}, "c": [1, 2]} -> {"a.b": "1", "c": "[1, 2]"}; dataclasses count as dicts."""
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        config = dataclasses.asdict(config)
    if not isinstance(config, Mapping):
        raise SelfdError(f"cell config of type {type(config).__name__}: expected a mapping")
    flat: dict[str, str] = {}
    for key, value in config.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            value = dataclasses.asdict(value)
        if isinstance(value, Mapping) and value:
            flat.update(flatten_params(value, name))
        else:
            flat[clean_key(name)] = clip(_text(value), MAX_PARAM_VALUE)
    return flat


def clean_tags(tags: Mapping | None) -> dict[str, str]:
    """Tags as MLflow strings (keys cleaned, values clipped)."""
    return {clean_key(k): clip(_text(v), MAX_TAG_VALUE) for k, v in (tags or {}).items()}


@functools.lru_cache(maxsize=None)
def git_state(cwd: str | None = None) -> tuple[str, bool | None]:
    """(HEAD's 40-hex commit of the selfd checkout, whether tracked files differ from it);
    ("unknown", None) when selfd is not installed from a repository. The checkout is selfd's,
    not the working directory's."""
    cwd = cwd or str(Path(__file__).resolve().parent)

    def git(*args):
        return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=30)
    try:
        head = git("rev-parse", "HEAD")
        if head.returncode != 0 or not _COMMIT.fullmatch(head.stdout.strip()):
            return "unknown", None
        return head.stdout.strip(), git("diff", "--quiet", "HEAD").returncode != 0
    except (OSError, subprocess.TimeoutExpired):
        return "unknown", None


def git_commit(cwd: str | None = None) -> str:
    """HEAD's 40-hex commit (dirtiness is git_state's second value), or "unknown"."""
    return git_state(cwd)[0]


def command_line() -> str:
    """The command that started this process, as a shell would take it back."""
    return shlex.join(getattr(sys, "orig_argv", None) or [sys.executable, *sys.argv])
