"""Finding the mirror's centre in a frame: a circle fitted to the edge of the robot's own body.

The robot's body is reflected at the centre of the mirror as a dark disc centred on the mirror
axis. Along rays from a guessed centre, the first bright sample beyond the body marks its edge;
an algebraic least-squares circle through those edge points (u² + v² + D u + E v + F = 0) gives
the centre and radius [px]. Used by the line extractor to track a drifting mirror, and by the
calibration tool.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from localization import _kernels

BRIGHT = 60  # the body is darker than this in every channel; the carpet is brighter in one


@dataclass(frozen=True)
class BodyRays:
    """Where :func:`body_circle` looks in frames of one size, about one guessed centre: the rays'
    angles [rad], the radii along them [px] and their pixels (flat row-major indices, int64,
    (rays, radii)). The line extractor keeps one until its rays move."""

    angles: NDArray
    radii: NDArray
    pixels: NDArray

    @staticmethod
    def around(center: tuple[float, float], radius: float, rays: int, shape: tuple[int, ...]) -> BodyRays:
        """The rays from ``center`` (u, v) [px] through ``radius`` [px] (from 0.6 to 1.4 of it, in
        half pixels) in frames of ``shape`` (height, width, ...), clipped to the frame."""
        height, width = shape[:2]
        angles = np.linspace(0.0, 2.0 * math.pi, rays, endpoint=False)
        radii = np.arange(max(radius * 0.6, 1.0), radius * 1.4, 0.5)
        u = np.clip(np.rint(center[0] + radii[None, :] * np.cos(angles)[:, None]).astype(int), 0, width - 1)
        v = np.clip(np.rint(center[1] + radii[None, :] * np.sin(angles)[:, None]).astype(int), 0, height - 1)
        return BodyRays(angles, radii, np.ascontiguousarray(v * width + u, dtype=np.int64))


def body_circle(
    frame: NDArray,
    center: tuple[float, float],
    radius: float,
    rays: int = 90,
    brightness: int = BRIGHT,
    body_rays: BodyRays | None = None,
) -> tuple[float, float, float] | None:
    """(cx, cy, r) of the body's edge near ``center``/``radius`` [px] in a BGR uint8 ``frame``, or
    None if not found; ``body_rays``: :meth:`BodyRays.around` of the same arguments, if kept."""
    if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(f"body_circle: expected a BGR uint8 frame, got {frame.dtype} {frame.shape}")
    body = body_rays if body_rays is not None else BodyRays.around(center, radius, rays, frame.shape)
    rays = len(body.angles)
    # The first sample of each ray brighter than the body in a channel: one C loop
    # (localization/_kernels.c) where numpy's gather of every sample took a millisecond cold.
    first = np.empty(rays, np.int64)
    found_count = _kernels.first_bright(
        np.ascontiguousarray(frame), body.pixels, rays, len(body.radii), brightness, first
    )
    if found_count < 0.8 * rays:
        return None
    found = first >= 0
    edge = body.radii[first[found]] - 0.25
    eu = center[0] + edge * np.cos(body.angles[found])
    ev = center[1] + edge * np.sin(body.angles[found])
    system = np.column_stack([eu, ev, np.ones_like(eu)])
    (d, e, f), *_ = np.linalg.lstsq(system, -(eu * eu + ev * ev), rcond=None)
    cx, cy = -d / 2.0, -e / 2.0
    squared = cx * cx + cy * cy - f
    if not (math.isfinite(cx) and math.isfinite(cy) and squared > 0):
        return None
    return float(cx), float(cy), float(math.sqrt(squared))
