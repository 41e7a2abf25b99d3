"""Frame sources: the real omnidirectional camera (V4L2), recorded frames (a file) and the
simulated camera, behind one interface (the robot file picks one by name: :mod:`drivers.cameras`).

A source is started, grabs frames at its own rate on its own thread, and hands the newest one
out with ``latest()`` — (frame BGR uint8, monotonic stamp [s]) or None — so the control loop
never waits for the camera. The stamp is the frame's capture time as well as the source knows
it: the driver's own time stamp of the frame, for a V4L2 camera whose driver gives one (on
CLOCK_MONOTONIC, which ``time.monotonic`` reads); else when ``grab`` returned (a V4L2 ``read``
waits for the next exposure to end); or when it was called, for one that renders the scene as
it is at the call (the simulated camera: ``captured_at_call=True``). The localizer uses it to
carry the frame's line points to the present.

A V4L2 camera is opened one way by everyone (:func:`open_v4l2`: the agent, ``omni-doctor``,
``omni-calibrate``): OpenCV's V4L2 backend, the robot file's pixel format and rate and the
camera model's size (:class:`CaptureSettings`), one driver buffer, each setting read back and
a device that does not take it refused in one line. With one buffer a frame is at most one
period old when it is read; a driver that keeps more buffers anyway has its queued frames
dropped (:class:`V4l2Capture`), by their driver stamps.

A source may also process each frame on its thread as it arrives (:meth:`FrameSource.process_with`;
the agent's localization works there: robot_agent/runtime/concurrent_localizer.py): ``latest()`` then
hands out what the processing returned, with the frame's stamp, and the control loop's cycle
does not pay for it.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Any

import cv2
import numpy as np

from drivers.cameras import RATE_HZ, CaptureSettings

log = logging.getLogger(__name__)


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
        stamp_of_last: Callable[[], float | None] | None = None,
        on_close: Callable[[], None] | None = None,
    ) -> None:
        """``stamp_of_last()``, called after each grab, gives that frame's capture time as its
        driver stamped it (monotonic [s]), or None where the driver gives none; ``on_close``
        releases the device once the thread has stopped."""
        self._grab, self._period, self.name = grab, 1.0 / rate, name
        self._captured_at_call = captured_at_call
        self._stamp_of_last, self._on_close = stamp_of_last, on_close
        self._process: Callable[[np.ndarray, float], object] | None = None
        self._reads: Callable[[], np.ndarray] | None = None
        self._lock = threading.Lock()
        self._newest: tuple[Any, float] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.frames = 0
        self.failures = 0
        self.processing_failures = 0
        self.processing_s = 0.0  # this thread's CPU seconds in process_with's function

    def process_with(
        self, process: Callable[[np.ndarray, float], object], reads: Callable[[], np.ndarray] | None = None
    ) -> None:
        """Before :meth:`start`: run ``process(frame, stamp)`` on every frame on the camera's
        thread; ``latest()`` then gives its result. A frame whose processing raises is a failed
        frame (logged). ``reads()``, called on the camera's thread before each grab, gives the
        flat indices of the only pixels ``process`` reads (:meth:`pixels_read`)."""
        if self._thread is not None:
            raise RuntimeError(f"{self.name}: process_with() after start()")
        self._process, self._reads = process, reads

    def pixels_read(self) -> np.ndarray | None:
        """The flat pixel indices (row-major) that the processing reads of the next frame, or None
        (all of them, or none processes frames). A source that renders its frames (the
        simulation's) may render only these; a camera reads the whole frame all the same."""
        return self._reads() if self._reads is not None and self._process is not None else None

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
            captured = called if self._captured_at_call else self._capture_time()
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

    def _capture_time(self) -> float:
        """The last grab's frame's capture time: its driver's stamp, else now."""
        stamped = self._stamp_of_last() if self._stamp_of_last is not None else None
        return time.monotonic() if stamped is None else stamped

    def latest(self) -> tuple[Any, float] | None:
        """(the newest frame, or what processing made of it; its capture stamp [s]) or None."""
        with self._lock:
            return self._newest

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        if self._on_close is not None and (self._thread is None or not self._thread.is_alive()):
            self._on_close()
            self._on_close = None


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


MAX_STAMP_AGE_S = 1.0
"""A driver stamp older than this, or later than now, is not on this computer's monotonic clock
(a driver that stamps on another clock, or not at all): the frame is stamped when it is read."""


@contextlib.contextmanager
def _opencv_quiet() -> Iterator[None]:
    """OpenCV's own warnings off (they are printed, not raised): what went wrong is said once,
    in a :class:`CameraError`."""
    opencv_log = cv2.utils.logging
    before = opencv_log.getLogLevel()
    opencv_log.setLogLevel(opencv_log.LOG_LEVEL_ERROR)
    try:
        yield
    finally:
        opencv_log.setLogLevel(before)


def fourcc_text(code: float) -> str:
    """A FOURCC as ``CAP_PROP_FOURCC`` gives it (the first character in the lowest byte) as text."""
    value = int(code)
    text = "".join(chr((value >> (8 * i)) & 0xFF) for i in range(4))
    return text if text.isprintable() and value > 0 else f"format {value}"


class V4l2Capture:
    """A V4L2 camera opened at :class:`CaptureSettings` (:func:`open_v4l2`).

    :meth:`read` gives the newest frame: frames the driver queued while nobody read (more than
    one period old by its stamps) are dropped, as many as it keeps buffers. ``stamp`` is the
    driver's capture time of the frame last read (monotonic [s]), or None where it gives none.
    """

    def __init__(self, capture: Any, rate_hz: float, buffers: int) -> None:
        self._capture, self._period, self.buffers = capture, 1.0 / rate_hz, buffers
        self.stamp: float | None = None
        self.dropped = 0

    def read(self) -> np.ndarray | None:
        for _ in range(self.buffers + 1):  # the last grab waits for an exposure: never stale
            if not self._capture.grab():
                self.stamp = None
                return None
            now = time.monotonic()
            self.stamp = _driver_stamp(self._capture.get(cv2.CAP_PROP_POS_MSEC), now)
            if self.stamp is None or now - self.stamp <= self._period:
                break
            self.dropped += 1
        ok, frame = self._capture.retrieve()
        return frame if ok else None

    def read_exposed_from_now(self) -> np.ndarray | None:
        """A frame exposed after this call, stamps or not: whatever the driver's buffers hold is
        read and left (for a camera read now and then, such as a calibration's)."""
        frame = None
        for _ in range(self.buffers + 1):
            frame = self.read()
        return frame

    def release(self) -> None:
        self._capture.release()


def _driver_stamp(msec: float, now: float) -> float | None:
    """``CAP_PROP_POS_MSEC`` of a V4L2 capture (the buffer's time stamp [ms]) as a monotonic
    time [s], or None when it is none or not on this clock (:data:`MAX_STAMP_AGE_S`)."""
    stamp = msec / 1000.0
    return stamp if msec > 0 and now - MAX_STAMP_AGE_S <= stamp <= now else None


def open_v4l2(device: str, settings: CaptureSettings) -> V4l2Capture:
    """The V4L2 camera at ``device`` (``/dev/videoN``) through OpenCV's V4L2 backend, set to
    ``settings`` with one driver buffer; CameraError, in one line naming the device, when it
    cannot be opened or does not take a setting (each one is read back)."""
    with _opencv_quiet():
        capture = cv2.VideoCapture(device, cv2.CAP_V4L2)
        if not capture.isOpened():
            raise CameraError(f"camera {device}: cannot open (no V4L2 device there, or no permission)")
        try:
            capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)
            capture.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter.fourcc(*settings.pixel_format))
            capture.set(cv2.CAP_PROP_FRAME_WIDTH, settings.width)
            capture.set(cv2.CAP_PROP_FRAME_HEIGHT, settings.height)
            capture.set(cv2.CAP_PROP_FPS, settings.rate_hz)
            width, height = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
            pixel_format, rate = fourcc_text(capture.get(cv2.CAP_PROP_FOURCC)), capture.get(cv2.CAP_PROP_FPS)
            buffers = max(1, int(capture.get(cv2.CAP_PROP_BUFFERSIZE)))
        except BaseException:
            capture.release()
            raise
    given = f"{width}×{height} {pixel_format} at {rate:g} Hz" if rate > 0 else f"{width}×{height} {pixel_format}"
    wrong = (
        (width, height) != (settings.width, settings.height)
        or pixel_format != settings.pixel_format
        or not abs(rate - settings.rate_hz) <= 0.05 * settings.rate_hz
    )
    if wrong:
        capture.release()
        unsaid = "" if rate > 0 else " (it does not say its rate)"
        raise CameraError(f"camera {device}: asked for {settings}, it gives {given}{unsaid}")
    return V4l2Capture(capture, settings.rate_hz, buffers)


def v4l2_camera(device: str, settings: CaptureSettings) -> FrameSource:
    """The robot's camera at ``device`` (e.g. /dev/video0) opened at ``settings``
    (:func:`open_v4l2`) and read at their rate, each frame stamped by its driver where it can."""
    camera = open_v4l2(device, settings)
    return FrameSource(
        camera.read,
        settings.rate_hz,
        name=f"camera {device}",
        stamp_of_last=lambda: camera.stamp,
        on_close=camera.release,
    )


IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def read_image(file: str | FilePath) -> np.ndarray:
    """The image ``file`` as BGR uint8; CameraError, in one line (not OpenCV's warning), when it
    is missing or not an image OpenCV reads."""
    path = FilePath(file)
    if not path.is_file():
        raise CameraError(f"image {file}: not found")
    with _opencv_quiet():
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise CameraError(f"image {file}: not an image OpenCV reads")
    return image


def file_camera(device: str, settings: CaptureSettings) -> FrameSource:
    """Recorded frames as a camera: ``device`` is a video file (anything OpenCV reads) or a
    folder of images (read in name order), played in a loop at the settings' rate; CameraError
    when there is nothing to play."""
    rate = settings.rate_hz
    path = FilePath(device)
    if not path.exists():
        raise CameraError(f"camera file {device}: not found")
    if path.is_dir():
        images = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not images:
            raise CameraError(f"camera file {device}: a folder without images ({', '.join(IMAGE_SUFFIXES)})")
        names = itertools.cycle(images)
        return FrameSource(lambda: read_image(next(names)), rate, name=f"camera {device}")
    with _opencv_quiet():
        capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise CameraError(f"camera file {device}: not a video OpenCV reads")

    def next_frame() -> np.ndarray | None:
        ok, frame = capture.read()
        if not ok:  # the end: from the start again
            capture.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, frame = capture.read()
        return frame if ok else None

    return FrameSource(next_frame, rate, name=f"camera {device}", on_close=capture.release)


@dataclass(frozen=True)
class CameraProbe:
    """What a camera delivered when opened at its settings (:func:`probe_camera`).

    Attributes:
        device: what was opened.
        frames: frames read.
        size: (height, width) of the last frame [px]; None when no frame came.
        rate_hz: frames per second over the probe.
        driver_stamps: whether every frame came with a driver stamp on this computer's clock.
    """

    device: str
    frames: int
    size: tuple[int, int] | None
    rate_hz: float
    driver_stamps: bool


def probe_camera(device: str, settings: CaptureSettings, seconds: float = 1.0) -> CameraProbe:
    """Open ``device`` as the agent does (:func:`open_v4l2`) and read frames for ``seconds`` (at
    least three); CameraError if it cannot be opened or refuses the settings. Nothing else uses
    the camera meanwhile."""
    camera = open_v4l2(device, settings)
    try:
        frames, shape, stamped = 0, None, True
        started = time.monotonic()
        while frames < 3 or time.monotonic() - started < seconds:
            frame = camera.read()
            if frame is None:
                break
            frames, shape = frames + 1, (int(frame.shape[0]), int(frame.shape[1]))
            stamped = stamped and camera.stamp is not None
        elapsed = time.monotonic() - started
    finally:
        camera.release()
    rate = frames / elapsed if elapsed > 0 else 0.0
    return CameraProbe(device, frames, shape, rate, stamped and frames > 0)
