"""Whether a process still runs: stale temp dirs and RUNNING runs of dead processes are cleaned by it."""
from __future__ import annotations

import os


def pid_alive(pid: int) -> bool:
    """True while process `pid` exists on this host (another user's process counts as alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
