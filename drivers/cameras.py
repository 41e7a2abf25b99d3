"""The robot's camera sources, by the name the robot file's ``[camera] source`` gives them, as
python-can picks an interface by name (:data:`CAMERAS`).

Each source opens ``[camera] device`` as a :class:`drivers.camera.FrameSource` (frames on a
thread of their own, the newest one handed out): ``v4l2``, the omnidirectional camera
(``/dev/videoN``); ``file``, recorded frames (a video file, or a folder of images in name
order) played in a loop at the camera's rate, for a bench or a replay. The simulated camera is
not a source of the robot file: ``--sim`` and ``--hil`` render the field from the simulated
body instead (:mod:`robot_agent.hardware`). A new source is a function
``(device, CaptureSettings) -> FrameSource`` and one line here. This module imports no OpenCV: the
configuration checks the name without loading it.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from drivers.camera import FrameSource

RATE_HZ = 30.0
"""The rate at which a camera is read unless its robot file says another [Hz]."""


@dataclass(frozen=True)
class CaptureSettings:
    """How a V4L2 camera is opened (the robot file's ``[camera]`` and its camera model).

    Attributes:
        width, height: the frame size [px]; the camera model's ``image_size``.
        rate_hz: frames per second asked of the device, and the rate the camera is read at [Hz].
        pixel_format: the V4L2 pixel format, a FOURCC such as ``YUYV`` or ``MJPG``.
    """

    width: int = 480
    height: int = 480
    rate_hz: float = RATE_HZ
    pixel_format: str = "YUYV"

    def __post_init__(self) -> None:
        if len(self.pixel_format) != 4 or not self.pixel_format.isascii():
            raise ValueError(f"pixel format {self.pixel_format!r}: a FOURCC is four ASCII characters (YUYV, MJPG)")

    def __str__(self) -> str:
        return f"{self.width}×{self.height} {self.pixel_format} at {self.rate_hz:g} Hz"


CAMERAS = {"v4l2": "drivers.camera:v4l2_camera", "file": "drivers.camera:file_camera"}


def open_camera(source: str, device: str, settings: CaptureSettings | None = None) -> FrameSource:
    """The camera ``source`` (a key of :data:`CAMERAS`) at ``device`` opened at ``settings``
    (default :class:`CaptureSettings`), not started yet; ``drivers.camera.CameraError`` (naming
    the device) when it cannot be opened or does not take them."""
    try:
        module, name = CAMERAS[source].split(":")
    except KeyError:
        raise ValueError(f"no camera source {source!r}; there are {', '.join(sorted(CAMERAS))}") from None
    opener = getattr(importlib.import_module(module), name)
    return opener(device, settings or CaptureSettings())
