"""The localizer shared by the control loop and the camera's thread.

The control loop runs at 1/δ (50 Hz) and needs, every cycle, the pose estimate carried to the
present by odometry; the camera delivers frames at its own rate (30 Hz), and each costs a line
extraction and a particle-filter update (1-2 ms here, several times that on a small onboard
computer). So the frames are used where they arrive: on the camera's thread
(:meth:`drivers.camera.FrameSource.process_with`), which extracts the lines and weighs the
particles, while the loop only moves them by odometry and reads the estimate. The loop's cycle no
longer waits for a frame's work, and a frame is used as it arrives rather than at the next cycle.

The two threads share one interpreter lock, though: a frame worked on while the loop works
slowed the loop's cycle (the NMPC's p95 doubled, every numpy call a hand-over of the GIL). So the
camera's thread does a frame's work while the loop sleeps: the loop says when it goes idle and
until when (:meth:`loop_idle`) and when it wakes (:meth:`loop_busy`), and a frame waits for an
idle stretch long enough for its work (1.5 times the last frame's), at most ``MAX_WAIT_S``: a
loop that never idles (overrunning, or not started yet) does not starve the localization. Once
the loop has ended (:meth:`loop_ended`) frames are no longer used: nothing needs the estimate,
and under emulation the frames' work, back to back, slowed the agent's shutdown (the quick stop,
the drives' SDO exchanges) past the unit's watchdog (3.1 s against ``WatchdogSec=2s``).

One lock keeps the filter consistent: an odometry step (particles and the stamped odometry chain
together) and a frame's correction (its points carried to the newest odometry step, the update,
the estimate) each happen whole. The extraction, the larger half of a frame's work, runs outside
it. :class:`localization.localizer.Localizer` stays single-threaded and pure; this is the
agent's only place that shares it.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

from numpy.typing import ArrayLike, NDArray

from localization.localizer import Localizer
from localization.mcl import PoseEstimate


@dataclass(frozen=True)
class FrameResult:
    """What the camera's thread made of one frame: whether it corrected the filter, and how long
    the frame's work took there (extraction and correction) [s]."""

    used: bool
    work_s: float


MAX_WAIT_S = 0.1  # the longest a frame waits for the loop to idle [s]
FIRST_WORK_S = 0.003  # the work expected of the first frame [s]


class ConcurrentLocalizer:
    """:class:`Localizer` for the loop (:meth:`predict`, :meth:`estimate`, :meth:`loop_idle`,
    :meth:`loop_busy`, :meth:`loop_ended`) and the camera's thread (:meth:`on_frame`), see the
    module docstring."""

    def __init__(self, localizer: Localizer) -> None:
        self.localizer = localizer
        self._lock = threading.Lock()
        self._loop_state = threading.Condition()
        self._idle_until = math.inf  # monotonic [s] until which the loop sleeps (inf: not started)
        self._last_work_s = FIRST_WORK_S
        self._ended = False

    def loop_idle(self, until: float) -> None:
        """The loop goes to sleep until monotonic ``until`` [s]."""
        with self._loop_state:
            self._idle_until = until
            self._loop_state.notify_all()

    def loop_ended(self) -> None:
        """The loop ended: frames are no longer used (and none waits for the loop)."""
        with self._loop_state:
            self._ended = True
            self._idle_until = math.inf
            self._loop_state.notify_all()

    def loop_busy(self) -> None:
        """The loop woke up and works. Wakes no one: a frame waiting for an idle stretch cannot
        start in a busy one (it waits for the next :meth:`loop_idle`, or its deadline), and a
        wake-up of the camera's thread every cycle only to wait again cost the agent CPU."""
        with self._loop_state:
            self._idle_until = -math.inf

    def _wait_for_idle(self) -> None:
        """Until the loop sleeps long enough for a frame's work, or ``MAX_WAIT_S`` passed."""
        needed = 1.5 * self._last_work_s
        deadline = time.monotonic() + MAX_WAIT_S
        with self._loop_state:
            while True:
                now = time.monotonic()
                if self._idle_until - now >= needed or now >= deadline:
                    return
                # Busy, or idle too briefly: the next change (the loop waking or going idle).
                self._loop_state.wait(deadline - now)

    def predict(self, displacement: ArrayLike, stamp: float) -> None:
        """The loop's odometry step (:meth:`Localizer.predict`), up to monotonic ``stamp`` [s]."""
        with self._lock:
            self.localizer.predict(displacement, stamp=stamp)

    def place(self, pose: tuple[float, float, float], std: tuple[float, float, float]) -> None:
        """Start the filter again around ``pose`` (x, y [m], θ [rad], field frame) with ``std``
        (:meth:`Localizer.initialize`): an operator said where the robot stands."""
        with self._lock:
            self.localizer.initialize(pose, std)

    def estimate(self) -> PoseEstimate:
        """The newest estimate, carried by odometry to the last step."""
        with self._lock:
            return self.localizer.estimate()

    def pixels_read(self) -> NDArray:
        """The pixels :meth:`on_frame` reads of the next frame (the camera's thread):
        :meth:`localization.lines.LineExtractor.pixels_read`."""
        return self.localizer.extractor.pixels_read()

    def on_frame(self, frame: NDArray, stamp: float) -> FrameResult:
        """A frame captured at monotonic ``stamp`` [s] (the camera's thread): its lines, then the
        correction, carried to the present by the odometry since ``stamp``."""
        self._wait_for_idle()
        if self._ended:
            return FrameResult(False, 0.0)
        started = time.monotonic()
        measurement = self.localizer.measure(frame)  # the extractor is this thread's alone
        with self._lock:
            used = self.localizer.correct_measurement(measurement, stamp)
            self.localizer.estimate()  # the cluster estimate here, not in the loop's next cycle
        self._last_work_s = time.monotonic() - started
        return FrameResult(used, self._last_work_s)
