"""A V4L2 camera as OpenCV's V4L2 backend presents it, for a machine without one.

:class:`FakeV4l2Camera` behaves as ``cv2.VideoCapture(device, cv2.CAP_V4L2)`` does on a real
device, as far as drivers/camera.py relies on it:

- ``set`` of the pixel format, size and rate takes a mode the device has, and otherwise leaves
  the one it had (a V4L2 driver answers VIDIOC_S_FMT with the nearest format it supports; the
  caller learns it only by reading back); ``set(CAP_PROP_BUFFERSIZE)`` asks for buffers, and a
  driver may keep more (``least_buffers``).
- The device exposes a frame every period from the moment it is opened, into a free buffer: when
  every buffer is full because nobody read, the exposure is lost, so the frames left queued are
  the oldest ones (as VIDIOC_DQBUF hands out the oldest filled buffer).
- ``grab`` hands out the oldest queued frame, or waits for the next exposure; ``get
  (CAP_PROP_POS_MSEC)`` is that frame's time stamp on CLOCK_MONOTONIC [ms] (0 for a driver
  without time stamps); ``retrieve`` gives the frame, its first pixel the frame's number.

:func:`install` puts the fake behind ``cv2.VideoCapture`` for the devices named (anything else
goes to OpenCV itself), and records every ``set`` each opening made.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from drivers.camera import fourcc_text

Mode = tuple[int, int, str, float]  # width, height, FOURCC, rate [Hz]


@dataclass
class FakeV4l2Device:
    """What one /dev/videoN can do, and what was done to it."""

    modes: tuple[Mode, ...] = ((480, 480, "YUYV", 30.0), (640, 480, "YUYV", 30.0), (480, 480, "MJPG", 30.0))
    driver_stamps: bool = True
    least_buffers: int = 1
    openings: list[list[tuple[int, float]]] = field(default_factory=list)  # the sets of each opening
    cameras: list[FakeV4l2Camera] = field(default_factory=list)


class FakeV4l2Camera:
    """One opening of a :class:`FakeV4l2Device` (see the module docstring)."""

    def __init__(self, device: FakeV4l2Device) -> None:
        self.device = device
        self.mode: Mode = device.modes[0]
        self.buffers = max(4, device.least_buffers)  # OpenCV's default count
        self._asked: dict[int, float] = {}
        self.sets: list[tuple[int, float]] = []
        device.openings.append(self.sets)
        device.cameras.append(self)
        self.released = False
        self.exposures: dict[int, float] = {}  # every frame's exposure time [s], lost ones too
        self._number = 0
        self._restart()

    def _restart(self) -> None:
        """Streaming (re)starts with the current mode: the queue is empty, exposures from now."""
        self._queue: list[tuple[int, float]] = []  # (frame number, exposure time [s])
        self._next_exposure = time.monotonic() + 1.0 / self.mode[3]
        self._held: tuple[int, float] | None = None

    def isOpened(self) -> bool:
        return not self.released

    def _expose_until(self, now: float) -> None:
        period = 1.0 / self.mode[3]
        while self._next_exposure <= now:
            self._number += 1
            self.exposures[self._number] = self._next_exposure
            if len(self._queue) < self.buffers:  # a free buffer; else the exposure is lost
                self._queue.append((self._number, self._next_exposure))
            self._next_exposure += period

    def set(self, prop: int, value: float) -> bool:
        self.sets.append((prop, value))
        if prop == cv2.CAP_PROP_BUFFERSIZE:
            self.buffers = max(int(value), self.device.least_buffers)
        elif prop in (cv2.CAP_PROP_FOURCC, cv2.CAP_PROP_FRAME_WIDTH, cv2.CAP_PROP_FRAME_HEIGHT, cv2.CAP_PROP_FPS):
            self._asked[prop] = value
            width, height, pixel_format, rate = self.mode
            wanted = (
                int(self._asked.get(cv2.CAP_PROP_FRAME_WIDTH, width)),
                int(self._asked.get(cv2.CAP_PROP_FRAME_HEIGHT, height)),
                fourcc_text(self._asked.get(cv2.CAP_PROP_FOURCC, cv2.VideoWriter.fourcc(*pixel_format))),
                float(self._asked.get(cv2.CAP_PROP_FPS, rate)),
            )
            if wanted in self.device.modes:
                self.mode = wanted
            else:  # the nearest it has: the same format at another size or rate, or the old one
                for mode in self.device.modes:
                    if mode[:3] == wanted[:3]:
                        self.mode = mode
                        break
        else:
            return False
        self._restart()
        return True

    def get(self, prop: int) -> float:
        width, height, pixel_format, rate = self.mode
        values = {
            cv2.CAP_PROP_FRAME_WIDTH: width,
            cv2.CAP_PROP_FRAME_HEIGHT: height,
            cv2.CAP_PROP_FOURCC: cv2.VideoWriter.fourcc(*pixel_format),
            cv2.CAP_PROP_FPS: rate,
            cv2.CAP_PROP_BUFFERSIZE: self.buffers,
        }
        if prop == cv2.CAP_PROP_POS_MSEC:
            return self._held[1] * 1000.0 if self._held and self.device.driver_stamps else 0.0
        return float(values.get(prop, -1.0))

    def grab(self) -> bool:
        self._expose_until(time.monotonic())
        if not self._queue:
            time.sleep(max(0.0, self._next_exposure - time.monotonic()))
            self._expose_until(self._next_exposure)
        self._held = self._queue.pop(0)
        return True

    def retrieve(self) -> tuple[bool, np.ndarray | None]:
        if self._held is None:
            return False, None
        frame = np.zeros((self.mode[1], self.mode[0], 3), np.uint8)
        frame.flat[0:4] = np.frombuffer(int(self._held[0]).to_bytes(4, "little"), np.uint8)
        return True, frame

    def read(self) -> tuple[bool, np.ndarray | None]:
        return (self.grab() and self.retrieve()) or (False, None)

    def release(self) -> None:
        self.released = True


def frame_number(frame: np.ndarray) -> int:
    """The number :meth:`FakeV4l2Camera.retrieve` wrote into ``frame``."""
    return int.from_bytes(bytes(frame.flat[0:4]), "little")


def install(monkeypatch, devices: dict[str, FakeV4l2Device]) -> None:
    """``cv2.VideoCapture(path, cv2.CAP_V4L2)`` opens the fake for each path of ``devices``;
    every other opening is OpenCV's own."""
    real = cv2.VideoCapture

    def video_capture(source, *args):
        if source in devices and args == (cv2.CAP_V4L2,):
            return FakeV4l2Camera(devices[source])
        return real(source, *args)

    monkeypatch.setattr(cv2, "VideoCapture", video_capture)
