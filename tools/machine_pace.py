"""How fast this machine runs right now: fixed pieces of work timed in the same run as a figure.

This machine's speed varies by phase (a host shared with other guests): a cycle time or a CPU
share means something only beside what the same machine does, at the same time, with work that
never changes. :func:`baseline` times two such pieces, each back to back and right after a
sleep of one control period (the way the agent's loop wakes every cycle): 200 small numpy
operations (the same four 50 times, so warm after the first round) and one CAN frame sent on a
python-can virtual bus (code that runs once, as most of a cycle's code does). A sleep costs the
next piece of work a cold start (the caches and branch predictors of a core that idled, or that
the host gave to another guest meanwhile): the gap between the two figures of a pair is the
part of any figure that is the machine's, not the code's. ``bench/agent.py`` prints them before
its run, ``omni-sim`` after its run, in its summary.

:func:`timing` is the figures every benchmark prints for a measure: median and p95 [ms] (and,
for the measures whose tail matters, p99 and the maximum); :func:`print_rows` prints them.
"""

from __future__ import annotations

import json
import time
import uuid
from collections.abc import Callable

import can
import numpy as np

from drivers.can_bus import open_bus

BACK_TO_BACK = "baseline: fixed work, back to back"
AFTER_SLEEP = "baseline: fixed work after a sleep of δ"
FRAME_BACK_TO_BACK = "baseline: one CAN frame sent, back to back"
FRAME_AFTER_SLEEP = "baseline: one CAN frame sent after a sleep of δ"


def timing(name: str, seconds, *, tail: bool = False, **extra) -> dict:
    """``{"measure": name, "median_ms", "p95_ms", **extra}`` of durations given in seconds; with
    ``tail`` also ``p99_ms`` and ``max_ms``."""
    ms = np.asarray(seconds, dtype=float) * 1e3
    figures = {"median_ms": round(float(np.median(ms)), 4), "p95_ms": round(float(np.percentile(ms, 95)), 4)}
    if tail:
        figures |= {"p99_ms": round(float(np.percentile(ms, 99)), 4), "max_ms": round(float(ms.max()), 4)}
    return {"measure": name, **figures, **extra}


def print_rows(rows: list[dict], as_json: bool, width: int = 48) -> None:
    """A benchmark's rows on standard output: one JSON object a line, or the measure's name in
    a column of ``width`` and its figures after it."""
    for row in rows:
        if as_json:
            print(json.dumps(row), flush=True)
        else:
            figures = "   ".join(f"{key} {value}" for key, value in row.items() if key != "measure")
            print(f"{row['measure']:{width}s} {figures}", flush=True)


def _work(a: np.ndarray) -> float:
    total = 0.0
    for _ in range(50):
        total += float(np.sum(a * 2.0 + 1.0))
    return total


def _timed(name: str, work: Callable[[], object], sleep_s: float, repeats: int) -> dict:
    """``work()``'s time, each call right after a sleep of ``sleep_s`` [s] (0: back to back)."""
    times = []
    for _ in range(repeats):
        if sleep_s:
            time.sleep(sleep_s)
        start = time.perf_counter()
        work()
        times.append(time.perf_counter() - start)
    return timing(name, times)


def baseline(period_s: float = 0.02, repeats: int = 200) -> list[dict]:
    """The two fixed pieces of work, each ``repeats`` times back to back and right after
    sleeping ``period_s`` [s]: four :func:`timing` rows (about ``2 · repeats · period_s`` s)."""
    a = np.ones(64)
    rows = [
        _timed(BACK_TO_BACK, lambda: _work(a), 0.0, repeats),
        _timed(AFTER_SLEEP, lambda: _work(a), period_s, repeats),
    ]
    spec = f"virtual:machine-pace-{uuid.uuid4().hex}"
    sender, receiver = open_bus(spec), open_bus(spec)
    frame = can.Message(arbitration_id=0x201, data=bytes(6), is_extended_id=False)

    def send() -> None:
        sender.send(frame)

    try:
        rows.append(_timed(FRAME_BACK_TO_BACK, send, 0.0, repeats))
        rows.append(_timed(FRAME_AFTER_SLEEP, send, period_s, repeats))
    finally:
        sender.shutdown()
        receiver.shutdown()
    return rows
