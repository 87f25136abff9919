"""Processes sharing one cache and one tracking store: whether a process still runs (stale temp
dirs and RUNNING runs of dead processes are cleaned by it) and the file locks they take turns by."""
from __future__ import annotations

import fcntl
import os
from contextlib import contextmanager
from pathlib import Path


def pid_alive(pid: int) -> bool:
    """True while process `pid` exists on this host (another user's process counts as alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextmanager
def locked(path: Path, wait: bool = True):
    """Hold the exclusive lock on `path`; yields False at once (no wait) when another holds it.
    The kernel drops it with the process, so a killed holder never leaves it stale."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))  # waits while another holds it
            held = True
        except BlockingIOError:
            held = False
        try:
            yield held
        finally:
            if held:
                fcntl.flock(f, fcntl.LOCK_UN)
