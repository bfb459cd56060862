"""Process facts shared by the checkpoint and replay-snapshot writers (stale temporary files of dead writers)."""

from __future__ import annotations

import os


def pid_alive(pid: int) -> bool:
    """True when a process ``pid`` exists (also when it belongs to another user: EPERM)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
