"""Finding the mirror's centre in a frame: a circle fitted to the edge of the robot's own body.

The robot's body is reflected at the centre of the mirror as a dark disc centred on the mirror
axis. Along rays from a guessed centre, the first bright sample beyond the body marks its edge;
an algebraic least-squares circle through those edge points (u² + v² + D u + E v + F = 0) gives
the centre and radius [px]. Used by the line extractor to track a drifting mirror, and by the
calibration tool.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

BRIGHT = 60  # the body is darker than this in every channel; the carpet is brighter in one


def _samples(center: tuple[float, float], radius: float, rays: int, shape: tuple[int, ...]):
    """The rays' angles [rad], the radii along them [px], and their pixels (v, u), (rays, radii)."""
    height, width = shape[:2]
    angles = np.linspace(0.0, 2.0 * math.pi, rays, endpoint=False)
    radii = np.arange(max(radius * 0.6, 1.0), radius * 1.4, 0.5)
    u = np.clip(np.rint(center[0] + radii[None, :] * np.cos(angles)[:, None]).astype(int), 0, width - 1)
    v = np.clip(np.rint(center[1] + radii[None, :] * np.sin(angles)[:, None]).astype(int), 0, height - 1)
    return angles, radii, v, u


def body_circle_pixels(center: tuple[float, float], radius: float, rays: int, shape: tuple[int, ...]) -> NDArray:
    """The flat indices of the pixels :func:`body_circle` reads in a frame of ``shape``."""
    _, _, v, u = _samples(center, radius, rays, shape)
    return (v * shape[1] + u).ravel()


def body_circle(
    frame: NDArray, center: tuple[float, float], radius: float, rays: int = 90, brightness: int = BRIGHT
) -> tuple[float, float, float] | None:
    """(cx, cy, r) of the body's edge near ``center``/``radius`` [px], or None if not found."""
    angles, radii, v, u = _samples(center, radius, rays, frame.shape)
    bright = frame[v, u].max(axis=2) > brightness
    found = bright.any(axis=1)
    if found.sum() < 0.8 * rays:
        return None
    edge = radii[np.argmax(bright, axis=1)[found]] - 0.25
    eu = center[0] + edge * np.cos(angles[found])
    ev = center[1] + edge * np.sin(angles[found])
    system = np.column_stack([eu, ev, np.ones_like(eu)])
    (d, e, f), *_ = np.linalg.lstsq(system, -(eu * eu + ev * ev), rcond=None)
    cx, cy = -d / 2.0, -e / 2.0
    squared = cx * cx + cy * cy - f
    if not (math.isfinite(cx) and math.isfinite(cy) and squared > 0):
        return None
    return float(cx), float(cy), float(math.sqrt(squared))
