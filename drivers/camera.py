"""Frame sources: the real omnidirectional camera (V4L2) and the simulated one, behind one interface.

A source is started, grabs frames at its own rate on its own thread, and hands the newest one
out with ``latest()`` — (frame BGR uint8, monotonic stamp [s]) or None — so the control loop
never waits for the camera.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import cv2
import numpy as np


class CameraError(RuntimeError):
    """A camera that cannot be opened; the message names the device."""


class FrameSource:
    """Runs ``grab`` at ``rate`` Hz on a thread and keeps the newest frame."""

    def __init__(self, grab: Callable[[], np.ndarray | None], rate: float = 30.0, name: str = "camera") -> None:
        self._grab, self._period, self.name = grab, 1.0 / rate, name
        self._lock = threading.Lock()
        self._newest: tuple[np.ndarray, float] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.frames = 0
        self.failures = 0

    def start(self) -> FrameSource:
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        next_frame = time.monotonic()
        while not self._stop.is_set():
            try:
                frame = self._grab()
            except Exception:  # a camera glitch is a missing frame, never a dead thread
                frame = None
            if frame is None:
                self.failures += 1
            else:
                with self._lock:
                    self._newest = (frame, time.monotonic())
                self.frames += 1
            next_frame += self._period
            self._stop.wait(max(0.0, next_frame - time.monotonic()))

    def latest(self) -> tuple[np.ndarray, float] | None:
        with self._lock:
            return self._newest

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)


def v4l2_camera(device: str, rate: float = 30.0) -> FrameSource:
    """The robot's camera at ``device`` (e.g. /dev/video0); CameraError if it cannot be opened."""
    capture = cv2.VideoCapture(device)
    if not capture.isOpened():
        raise CameraError(f"camera {device}: cannot open")

    def grab() -> np.ndarray | None:
        ok, frame = capture.read()
        return frame if ok else None

    return FrameSource(grab, rate, name=f"camera {device}")
