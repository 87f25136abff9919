"""One command-line dialect for every selfd command (selfd/cli/).

Options are Hydra-style overrides, `key=value` in the sweep's grammar (lists `[200,112]`, `null`,
quoted strings). Every command honours --help (what it does, an example and its options; exit
0) and --cfg job (its resolved options; exit 0). Bad input is one `error:` line (exit 2),
Ctrl-C one `interrupted` line (exit 130), whenever it comes.

Nothing heavy is imported at module level: Ctrl-C while a command loads its libraries is one
line too, and --help is quick.
"""
from __future__ import annotations

import dataclasses
import inspect
import os
import signal
import sys
import threading
import typing
from typing import Callable, NoReturn, TypeVar

from selfd.errors import SelfdError

T = TypeVar("T")
HELP = ("-h", "--help")
CFG_JOB = ("--cfg job", "-c job")  # Hydra's flag: print the resolved options instead of running


def take(argv: list[str], *flags: str) -> tuple[bool, list[str]]:
    """(whether one of `flags`, each one or more words, is in argv; argv without them)."""
    found = False
    for flag in flags:
        words = flag.split()
        for i in range(len(argv) - len(words), -1, -1):
            if argv[i:i + len(words)] == words:
                found, argv = True, argv[:i] + argv[i + len(words):]
    return found, argv


def flags(argv: list[str]) -> tuple[bool, bool, list[str]]:
    """(--help given, --cfg job given, the other arguments); any other flag is an error."""
    wants_help, argv = take(argv, *HELP)
    wants_cfg, argv = take(argv, *CFG_JOB)
    if bad := next((a for a in argv if a.startswith("-")), None):
        raise SelfdError(f"unknown flag {bad!r}; flags: --help, --cfg job")
    return wants_help, wants_cfg, argv


def _comments(cls) -> dict[str, str]:
    """Field -> its comment in the class source: on its line, or the comment lines just above."""
    try:
        lines = inspect.getsource(cls).splitlines()[1:]
    except (OSError, TypeError):
        return {}
    found, above = {}, []
    for line in lines:
        code, _, comment = line.partition("#")
        name = code.split(":")[0].strip()
        if not code.strip():
            above.append(comment.strip())
            continue
        if name.isidentifier():
            found[name] = comment.strip() or " ".join(above)
        above = []
    return found


def show(value) -> str:
    """A value as it is typed on the command line."""
    if value is None or isinstance(value, bool):
        return {None: "null", True: "true", False: "false"}[value]
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(show(v) for v in value) + "]"
    return "''" if value == "" else str(value)


def usage(cls, doc: str, names: dict[str, str]) -> str:
    """doc, then each option as key=default with its comment."""
    comments, defaults = _comments(cls), {f.name: f.default for f in dataclasses.fields(cls)}
    items = [(f"{key}={show(defaults[field])}", comments.get(field, "")) for key, field in names.items()]
    width = max(len(item) for item, _ in items) + 2
    lines = [f"  {item:<{width}}{('# ' + c) if c else ''}".rstrip() for item, c in items]
    return (f"{doc.strip()}\n\noptions (key=default):\n" + "\n".join(lines)
            + "\n\nflags: --help (this), --cfg job (print the resolved options and exit)")


def _typed(value, text: str, hint, key: str):
    from selfd.sweep.options import fits, type_name
    if value is not None and not isinstance(value, str) and fits("", hint):
        value = text  # a string option: out=123 is the text "123"
    if type(value) is int and fits(0.5, hint):
        value = float(value)
    if not fits(value, hint):
        raise SelfdError(f"{key}={text}: expected {type_name(hint)}")
    return tuple(value) if isinstance(value, list) else value


def parse(cls: type[T], argv: list[str], doc: str = "", keys: dict[str, str] | None = None,
          old: dict[str, str] | None = None) -> T:
    """`["a=1", "b=[2,3]"]` -> cls(a=1, b=(2, 3)), each value checked against its field's type.
    --help prints `doc` and the options, --cfg job the resolved options (both exit 0).
    keys: command-line key -> field, where the command spells a field otherwise (image_size ->
    size); old: a former spelling -> the current one, refused with a line naming it."""
    from selfd.sweep.config import parse_overrides  # Hydra's grammar: Hydra lives in selfd.sweep
    spelled = {field: key for key, field in (keys or {}).items()}
    names = {spelled.get(f.name, f.name): f.name for f in dataclasses.fields(cls)}
    wants_help, wants_cfg, argv = flags(argv)
    if wants_help:
        print(usage(cls, doc or inspect.cleandoc(cls.__doc__ or ""), names))
        sys.exit(0)
    hints, values = typing.get_type_hints(cls), {}
    for key, value, text in parse_overrides(argv):
        if key in (old or {}):
            raise SelfdError(f"{key}={text}: this option is now {old[key]}= (see --help)")
        if key not in names:
            raise SelfdError(f"unknown option {key!r}; known: {', '.join(sorted(names))}")
        values[names[key]] = _typed(value, text, hints[names[key]], key)
    try:
        args = cls(**values)
    except TypeError as exc:
        raise SelfdError(str(exc)) from None
    if wants_cfg:
        print("\n".join(f"{key}: {show(getattr(args, field))}" for key, field in names.items()))
        sys.exit(0)
    return args


def conf_flags(argv: list[str], doc: str) -> tuple[bool, list[str]]:
    """--help and --cfg job of the commands that compose conf/ like the sweep (train, evaluate):
    --help prints `doc` and the config groups (exit 0); (--cfg job given, the other arguments)."""
    wants_help, wants_cfg, rest = flags(argv)
    if wants_help:
        from selfd.sweep.config import CONF_DIR, group_options
        groups = sorted(p.name for p in CONF_DIR.iterdir() if p.is_dir() and p.name != "table")
        lines = [f"  {g}: {', '.join(group_options(g))}" for g in groups]
        print(f"{doc.strip()}\n\nconfig groups (group=option):\n" + "\n".join(lines)
              + "\n\nany key of conf/config.yaml as key=value (selfd-sweep --help lists them)"
              + "\nflags: --help (this), --cfg job (print the resolved config and exit)")
        sys.exit(0)
    return wants_cfg, rest


def print_config(cfg: dict) -> None:
    import yaml
    print(yaml.safe_dump(cfg, sort_keys=False, default_flow_style=None, width=120), end="")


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


def _quiet_child() -> None:
    """In a forked worker (a render pool's, a DataLoader's): Ctrl-C reaches the whole process
    group, but only the command handles it, ending its workers, whose SIGTERM then ends them
    without a traceback (not a handler inherited from the command)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


_FORK_HOOK: list[bool] = []


def _interrupt(signum, frame) -> NoReturn:
    raise KeyboardInterrupt


def run(main: Callable[[list[str]], object]) -> None:
    """Run a CLI main; a SelfdError becomes one `error:` line on stderr and exit status 2,
    Ctrl-C (KeyboardInterrupt) one `interrupted` line and exit status 130. SIGTERM (e.g. a
    cluster's time limit) is Ctrl-C too, so MLflow runs end KILLED and caches stay whole."""
    try:  # everything inside: a Ctrl-C in the first instant is one line too
        if not _FORK_HOOK:
            os.register_at_fork(after_in_child=_quiet_child)
            _FORK_HOOK.append(True)
        previous = signal.signal(signal.SIGTERM, _interrupt)
        try:
            main(sys.argv[1:])
        finally:  # in-process callers (tests) get their own handler back
            signal.signal(signal.SIGTERM, previous)
    except SelfdError as exc:
        last_line(f"error: {exc}", 2)
    except KeyboardInterrupt:
        last_line("interrupted", 130)
    except BrokenPipeError:  # e.g. `selfd-sweep --help | head`: the reader left, nothing to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        sys.exit(1)
