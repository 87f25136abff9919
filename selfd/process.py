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


def reset_peak_memory() -> None:
    """Restart the kernel's record of this process's peak resident memory (Linux VmHWM); a no-op
    where /proc cannot do it."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass


def peak_memory_mb() -> float | None:
    """This process's peak resident memory in MiB since it started or since reset_peak_memory
    (Linux VmHWM; None elsewhere). Processes it starts are not counted."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return round(int(line.split()[1]) / 1024, 1)
    except (OSError, ValueError, IndexError):
        pass
    return None
