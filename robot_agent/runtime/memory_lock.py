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
  again.
* ``IdleCollector``: the loop's own garbage, collected at the end of each cycle (in the time the
  loop would sleep) rather than wherever an allocation happens to cross the collector's
  threshold: automatic collection is off while the loop runs. Left automatic, a young
  collection (40-150 µs) landed in one cycle of four and a middle one (0.7-1.5 ms) in one of
  fifty, inside the cycle, between sensing and acting.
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


class IdleCollector:
    """Automatic collection off inside ``with``; :meth:`collect` once per cycle, after its work.

    Every cycle the young generation, every ``middle_every`` cycles the middle one too, every
    ``full_every`` cycles all three (what came after the freeze: a few milliseconds, within the
    idle part of a cycle). The schedule keeps the collector's own ratios (10 young collections
    per middle one, 10 middle per full one); on leaving, automatic collection is restored as it
    was.
    """

    def __init__(self, middle_every: int = 10, full_every: int = 100) -> None:
        if not 1 <= middle_every <= full_every:
            raise ValueError("collections: 1 <= middle_every <= full_every")
        self.middle_every, self.full_every = middle_every, full_every
        self.cycles = 0
        self._was_enabled = False

    def __enter__(self) -> IdleCollector:
        self._was_enabled = gc.isenabled()
        gc.disable()
        return self

    def __exit__(self, *exc) -> None:
        if self._was_enabled:
            gc.enable()

    def collect(self) -> int:
        """One cycle's collection; returns the generation collected."""
        self.cycles += 1
        generation = 2 if self.cycles % self.full_every == 0 else 1 if self.cycles % self.middle_every == 0 else 0
        gc.collect(generation)
        return generation
