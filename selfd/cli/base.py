"""What every selfd command shares: `key=value` options into a dataclass, one `error:` line
for bad input (exit 2), one `interrupted` line for Ctrl-C (exit 130)."""
from __future__ import annotations

import dataclasses
import signal
import sys
import threading
import typing
from typing import Callable, NoReturn, TypeVar

from selfd.errors import SelfdError

T = TypeVar("T")


def _convert(text: str, typ, key: str):
    if typ is bool:
        if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
            raise SelfdError(f"{key}={text}: expected true or false")
        return text.lower() in ("true", "1", "yes")
    if typing.get_origin(typ) is tuple:  # e.g. size=200x112
        parts = text.lower().replace(",", "x").split("x")
        try:
            return tuple(int(p) for p in parts)
        except ValueError:
            raise SelfdError(f"{key}={text}: expected integers like 200x112") from None
    if typing.get_origin(typ) in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        typ = next(a for a in typing.get_args(typ) if a is not type(None))
        return None if text.lower() == "none" else _convert(text, typ, key)
    try:
        return typ(text)
    except ValueError:
        raise SelfdError(f"{key}={text}: expected {typ.__name__}") from None


def parse(cls: type[T], argv: list[str]) -> T:
    """`["a=1", "b=x"]` -> cls(a=1, b="x"); unknown keys and malformed items are errors."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    values = {}
    for item in argv:
        key, sep, text = item.partition("=")
        if not sep:
            raise SelfdError(f"argument {item!r}: expected key=value")
        if key not in names:
            raise SelfdError(f"unknown option {key!r}; known: {', '.join(sorted(names))}")
        values[key] = _convert(text, hints[key], key)
    try:
        return cls(**values)
    except TypeError as exc:
        raise SelfdError(str(exc)) from None


def close_bars() -> None:
    """Close every open tqdm bar: an exception skips their close(), and an unclosed bar redraws
    itself at exit, after the error line (tqdm's instances are a class-wide set)."""
    std = sys.modules.get("tqdm.std")
    for bar in list(getattr(getattr(std, "tqdm", None), "_instances", ())):
        bar.close()


def last_line(line: str, code: int) -> NoReturn:
    """Print `line` as the last thing on stderr (after any progress bar) and exit with `code`."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C adds no traceback now
    close_bars()
    sys.stdout.flush()
    print(line, file=sys.stderr, flush=True)
    sys.exit(code)


def run(main: Callable[[list[str]], object]) -> None:
    """Run a CLI main; a SelfdError becomes one `error:` line on stderr and exit status 2,
    Ctrl-C (KeyboardInterrupt) one `interrupted` line and exit status 130."""
    try:
        main(sys.argv[1:])
    except SelfdError as exc:
        last_line(f"error: {exc}", 2)
    except KeyboardInterrupt:
        last_line("interrupted", 130)
