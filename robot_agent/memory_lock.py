"""Locking the agent's memory in RAM (``mlockall``), so a page fault never stalls a control cycle.

Under systemd the unit grants the limit (``LimitMEMLOCK=infinity``); elsewhere the call usually
fails with EPERM or ENOMEM, which the agent reports as a warning and carries on: an unlocked
process still controls the robot, only with a rarer worst case.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

MCL_CURRENT = 1  # <sys/mman.h>: lock every page mapped now
MCL_FUTURE = 2  # ... and every page mapped later


def lock_memory() -> str | None:
    """``mlockall(MCL_CURRENT | MCL_FUTURE)``; None on success, else why it failed (one line)."""
    name = ctypes.util.find_library("c")
    if name is None:
        return "mlockall: no C library found"
    libc = ctypes.CDLL(name, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
        return None
    errno = ctypes.get_errno()
    hint = " (raise RLIMIT_MEMLOCK: LimitMEMLOCK=infinity in the unit)" if errno in (1, 12) else ""
    return f"mlockall: {os.strerror(errno)}{hint}"
