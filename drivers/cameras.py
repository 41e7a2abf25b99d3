"""The robot's camera sources, by the name the robot file's ``[camera] source`` gives them, as
python-can picks an interface by name (:data:`CAMERAS`).

Each source opens ``[camera] device`` as a :class:`drivers.camera.FrameSource` (frames on a
thread of their own, the newest one handed out): ``v4l2``, the omnidirectional camera
(``/dev/videoN``); ``file``, recorded frames (a video file, or a folder of images in name
order) played in a loop at the camera's rate, for a bench or a replay. The simulated camera is
not a source of the robot file: ``--sim`` and ``--hil`` render the field from the simulated
body instead (:mod:`robot_agent.hardware`). A new source is a function
``(device, rate) -> FrameSource`` and one line here. This module imports no OpenCV: the
configuration checks the name without loading it.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from drivers.camera import FrameSource

CAMERAS = {"v4l2": "drivers.camera:v4l2_camera", "file": "drivers.camera:file_camera"}


def open_camera(source: str, device: str, rate: float | None = None) -> FrameSource:
    """The camera ``source`` (a key of :data:`CAMERAS`) at ``device``, not started yet;
    ``drivers.camera.CameraError`` (naming the device) when it cannot be opened."""
    try:
        module, name = CAMERAS[source].split(":")
    except KeyError:
        raise ValueError(f"no camera source {source!r}; there are {', '.join(sorted(CAMERAS))}") from None
    opener = getattr(importlib.import_module(module), name)
    return opener(device) if rate is None else opener(device, rate)
