"""Memory that never stalls a control cycle: locked in RAM, and left alone by the collector.

* ``lock_memory``: ``mlockall``, so a page fault never stalls a cycle. Under systemd the unit
  grants the limit (``LimitMEMLOCK=infinity``); elsewhere the call usually fails with EPERM or
  ENOMEM, which the agent reports as a warning and carries on: an unlocked process still
  controls the robot, only with a rarer worst case.
* ``freeze_start_up_objects``: Python's cyclic garbage collector now and then walks every
  object it tracks (a full, generation-2 collection). After start-up that is every object that
  CasADi, Zenoh, numpy and the agent made, and the walk held a leader's loop for 150 ms about
  10 s into every omni-sim run (its followers' references jumped back when its plans resumed).
  Collected once and frozen (``gc.freeze``) before the loop, those objects are never walked
  again; the loop's own garbage is collected as before.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import time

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


def freeze_start_up_objects() -> tuple[int, float]:
    """Collect everything once, then move every surviving object out of the collector's reach
    (``gc.freeze``). Returns (objects frozen, the full collection's duration [s]): what each
    full collection in the loop would have cost without the freeze."""
    started = time.perf_counter()
    gc.collect()
    duration = time.perf_counter() - started
    gc.freeze()
    return gc.get_freeze_count(), duration
