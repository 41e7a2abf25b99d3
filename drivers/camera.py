"""Frame sources: the real omnidirectional camera (V4L2), recorded frames (a file) and the
simulated camera, behind one interface (the robot file picks one by name: :mod:`drivers.cameras`).

A source is started, grabs frames at its own rate on its own thread, and hands the newest one
out with ``latest()`` — (frame BGR uint8, monotonic stamp [s]) or None — so the control loop
never waits for the camera. The stamp is the frame's capture time as well as the source knows
it: when ``grab`` returned, for a V4L2 camera (its ``read`` waits for the next exposure to
end), or when it was called, for one that renders the scene as it is at the call (the
simulated camera: ``captured_at_call=True``). The localizer uses it to carry the frame's line
points to the present.

A source may also process each frame on its thread as it arrives (:meth:`FrameSource.process_with`;
the agent's localization works there: robot_agent/runtime/concurrent_localizer.py): ``latest()`` then
hands out what the processing returned, with the frame's stamp, and the control loop's cycle
does not pay for it.
"""

from __future__ import annotations

import itertools
import logging
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Any

import cv2
import numpy as np

log = logging.getLogger(__name__)

RATE_HZ = 30.0
"""The rate at which a camera is read [Hz]."""


class CameraError(RuntimeError):
    """A camera that cannot be opened; the message names the device."""


class FrameSource:
    """Runs ``grab`` at ``rate`` Hz on a thread and keeps the newest frame."""

    def __init__(
        self,
        grab: Callable[[], np.ndarray | None],
        rate: float = RATE_HZ,
        name: str = "camera",
        captured_at_call: bool = False,
    ) -> None:
        self._grab, self._period, self.name = grab, 1.0 / rate, name
        self._captured_at_call = captured_at_call
        self._process: Callable[[np.ndarray, float], object] | None = None
        self._lock = threading.Lock()
        self._newest: tuple[Any, float] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.frames = 0
        self.failures = 0
        self.processing_failures = 0
        self.processing_s = 0.0  # this thread's CPU seconds in process_with's function

    def process_with(self, process: Callable[[np.ndarray, float], object]) -> None:
        """Before :meth:`start`: run ``process(frame, stamp)`` on every frame on the camera's
        thread; ``latest()`` then gives its result. A frame whose processing raises is a failed
        frame (logged)."""
        if self._thread is not None:
            raise RuntimeError(f"{self.name}: process_with() after start()")
        self._process = process

    def start(self) -> FrameSource:
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        _below_real_time()
        next_frame = time.monotonic()
        while not self._stop.is_set():
            called = time.monotonic()
            try:
                frame = self._grab()
            except Exception:  # a camera glitch is a missing frame, never a dead thread
                frame = None
            captured = called if self._captured_at_call else time.monotonic()
            result: Any = frame
            if frame is not None and self._process is not None:
                started = time.thread_time()
                try:
                    result = self._process(frame, captured)
                except Exception:  # a bug there: no frames (the supervisor holds), said once
                    if not self.processing_failures:
                        log.exception("%s: processing a frame failed", self.name)
                    self.processing_failures += 1
                    result = None
                self.processing_s += time.thread_time() - started
            if result is None:
                self.failures += 1
            else:
                with self._lock:
                    self._newest = (result, captured)
                self.frames += 1
            # Behind (a grab slower than the period, a stall): the next frame one period from
            # now, not the missed ones back-to-back.
            next_frame = max(next_frame + self._period, time.monotonic() + self._period)
            self._stop.wait(next_frame - time.monotonic())

    def latest(self) -> tuple[Any, float] | None:
        """(the newest frame, or what processing made of it; its capture stamp [s]) or None."""
        with self._lock:
            return self._newest

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)


def _below_real_time() -> None:
    """Run the calling thread at normal priority (SCHED_OTHER) if it inherited a real-time one.

    The agent's unit runs it at SCHED_FIFO and every thread inherits that, but FIFO does not
    share a CPU between equal priorities: a camera thread that cannot keep up never sleeps and
    kept the control loop off its CPU (in the emulated systemd guest the agent stopped for
    minutes in the middle of its start-up). Below the loop, a slow camera costs frames, which
    the supervisor notices, instead of cycles. Lowering one's own priority needs no privilege.
    """
    if not hasattr(os, "sched_getscheduler"):
        return
    if os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def file_camera(device: str, rate: float = RATE_HZ) -> FrameSource:
    """Recorded frames as a camera: ``device`` is a video file (anything OpenCV reads) or a
    folder of images (read in name order), played in a loop at ``rate`` Hz; CameraError when
    there is nothing to play."""
    path = FilePath(device)
    if not path.exists():
        raise CameraError(f"camera file {device}: not found")
    if path.is_dir():
        images = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not images:
            raise CameraError(f"camera file {device}: a folder without images ({', '.join(IMAGE_SUFFIXES)})")
        names = itertools.cycle(images)
        return FrameSource(lambda: cv2.imread(str(next(names)), cv2.IMREAD_COLOR), rate, name=f"camera {device}")
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise CameraError(f"camera file {device}: not a video OpenCV reads")

    def next_frame() -> np.ndarray | None:
        ok, frame = capture.read()
        if not ok:  # the end: from the start again
            capture.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, frame = capture.read()
        return frame if ok else None

    return FrameSource(next_frame, rate, name=f"camera {device}")


def v4l2_camera(device: str, rate: float = RATE_HZ) -> FrameSource:
    """The robot's camera at ``device`` (e.g. /dev/video0); CameraError if it cannot be opened."""
    capture = cv2.VideoCapture(device)
    if not capture.isOpened():
        raise CameraError(f"camera {device}: cannot open")

    def grab() -> np.ndarray | None:
        ok, frame = capture.read()
        return frame if ok else None

    return FrameSource(grab, rate, name=f"camera {device}")


@dataclass(frozen=True)
class CameraProbe:
    """What a camera delivered when opened at a requested size and rate (:func:`probe_camera`).

    Attributes:
        device: what was opened.
        frames: frames read.
        size: (height, width) of the last frame [px]; None when no frame came.
        rate_hz: frames per second over the probe.
    """

    device: str
    frames: int
    size: tuple[int, int] | None
    rate_hz: float


def probe_camera(device: str, size: tuple[int, int], rate: float, seconds: float = 1.0) -> CameraProbe:
    """Open ``device`` (a V4L2 device such as /dev/video0, or anything OpenCV opens) asking for
    ``size`` (height, width) [px] and ``rate`` [Hz], and read frames for ``seconds`` (at least
    three); CameraError if it cannot be opened. Nothing else uses the camera meanwhile."""
    capture = cv2.VideoCapture(device)
    if not capture.isOpened():
        raise CameraError(f"camera {device}: cannot open")
    try:
        capture.set(cv2.CAP_PROP_FRAME_HEIGHT, size[0])
        capture.set(cv2.CAP_PROP_FRAME_WIDTH, size[1])
        capture.set(cv2.CAP_PROP_FPS, rate)
        frames, shape = 0, None
        started = time.monotonic()
        while frames < 3 or time.monotonic() - started < seconds:
            ok, frame = capture.read()
            if not ok:
                break
            frames, shape = frames + 1, (int(frame.shape[0]), int(frame.shape[1]))
        elapsed = time.monotonic() - started
    finally:
        capture.release()
    return CameraProbe(device, frames, shape, frames / elapsed if elapsed > 0 else 0.0)
