"""The localizer shared by the control loop and the camera's thread (robot_agent/runtime/concurrent_localizer.py):
a frame's work waits for the loop to sleep, never for ever, and the filter is used whole."""

from __future__ import annotations

import threading
import time

from robot_agent.runtime import concurrent_localizer
from robot_agent.runtime.concurrent_localizer import ConcurrentLocalizer


class RecordingLocalizer:
    """Stands in for localization.localizer.Localizer: records what is called, in order."""

    def __init__(self) -> None:
        self.calls: list[str] = []
        self.measured = threading.Event()

    def measure(self, frame):
        self.calls.append("measure")
        self.measured.set()
        return ("points of", frame)

    def correct_measurement(self, measurement, stamp):
        self.calls.append(f"correct {measurement[1]} at {stamp}")
        return True

    def estimate(self):
        self.calls.append("estimate")
        return "the estimate"

    def predict(self, displacement, stamp):
        self.calls.append(f"predict to {stamp}")


def test_a_frame_waits_while_the_loop_works_and_is_used_once_it_sleeps(monkeypatch):
    monkeypatch.setattr(concurrent_localizer, "MAX_WAIT_S", 30.0)  # only the loop's sleep lets it through
    inner = RecordingLocalizer()
    shared = ConcurrentLocalizer(inner)
    shared.loop_busy()
    results = []
    worker = threading.Thread(target=lambda: results.append(shared.on_frame("frame 1", 7.0)))
    worker.start()
    try:
        assert not inner.measured.wait(0.05)  # the loop works: the frame waits
        shared.loop_idle(until=time.monotonic() - 1.0)  # "idle" until a time already past: too short
        assert not inner.measured.wait(0.02)
        shared.loop_idle(until=time.monotonic() + 10.0)
    finally:
        worker.join(10.0)
    assert inner.calls == ["measure", "correct frame 1 at 7.0", "estimate"]
    assert results[0].used and results[0].work_s >= 0.0
    assert shared.estimate() == "the estimate"


def test_a_loop_that_never_sleeps_does_not_starve_the_frames(monkeypatch):
    monkeypatch.setattr(concurrent_localizer, "MAX_WAIT_S", 0.01)
    inner = RecordingLocalizer()
    shared = ConcurrentLocalizer(inner)
    shared.loop_busy()
    worker = threading.Thread(target=shared.on_frame, args=("frame 2", 8.0))
    worker.start()
    worker.join(10.0)
    assert not worker.is_alive() and inner.calls[:2] == ["measure", "correct frame 2 at 8.0"]


def test_before_the_loop_frames_do_not_wait_and_after_it_they_are_not_used():
    """Before the loop starts, frames are used at once (the filter settles during the start-up).
    Once it ended nothing needs them: their work, back to back beside the shutdown, slowed the
    quick stop under emulation past the unit's watchdog (tests/test_guest.py)."""
    inner = RecordingLocalizer()
    shared = ConcurrentLocalizer(inner)  # the loop has not started: frames go through
    shared.on_frame("frame 3", 9.0)
    shared.loop_busy()
    shared.loop_ended()
    result = shared.on_frame("frame 4", 10.0)
    shared.predict((0.1, 0.0, 0.0), stamp=11.0)
    assert inner.calls == ["measure", "correct frame 3 at 9.0", "estimate", "predict to 11.0"]
    assert not result.used
