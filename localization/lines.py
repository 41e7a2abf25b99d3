"""Field-line points from an omnidirectional frame: radial scan lines, green → white → green.

Along ``rays`` radial scan lines (evenly spaced in angle, over the useful ring of the mirror)
the pixels are classified with colour classes: white (bright, unsaturated: the lines) and green
(the carpet). A run of white with green just before and just after it is a line crossing; the
centre of the run, a pixel radius, goes through the camera model to a ground distance, and with
the ray's angle to a point in the robot frame [m]. The points per frame are capped (evenly
thinned) so the measurement update has a bounded cost.

The mirror centre drifts (a bump, a loose mount) and a few pixels of error there move far
points by decimetres. With ``track_center`` the extractor measures it in every frame: the
robot's own body appears as a dark disc centred on the mirror axis; its edge along each ray is
fitted with a circle (least squares) every ``center_interval`` frames, and when the fitted
centre moves by more than half a pixel the rays are re-centred.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from localization import _kernels
from localization.camera import CameraModel
from localization.mirror import BodyRays, body_circle


@dataclass(frozen=True)
class ColorClasses:
    """Pixel classes in BGR (learned by the calibration tool; defaults fit the simulation).

    White: every channel ≥ ``white_min`` and channel spread ≤ ``white_max_spread``.
    Green: G - max(B, R) ≥ ``green_margin`` and G ≥ ``green_min``.
    """

    white_min: int = 170
    white_max_spread: int = 60
    green_min: int = 70
    green_margin: int = 35


class BadFrame(ValueError):
    """A frame that cannot be used (missing, wrong size or type)."""


class LineExtractor:
    """Line points (robot frame) from frames of one camera model."""

    def __init__(
        self,
        model: CameraModel,
        rays: int = 90,
        max_points: int = 150,
        colors: ColorClasses | None = None,
        max_run_px: int = 40,
        gap_px: int = 3,
        line_width: float = 0.125,
        track_center: bool = True,
        center_interval: int = 10,
    ) -> None:
        self.model = model
        self.track_center = track_center
        self.center_interval = max(1, center_interval)
        self._frames = 0
        self.center = model.center_px
        self.colors = colors or ColorClasses()
        self.brightness = 0.0  # mean of the last frame's ray samples, all channels (0-255)
        self.max_points = max_points
        self.max_run_px = max_run_px
        self.gap_px = gap_px
        self.radii = np.arange(model.inner_px + 2.0, model.outer_px - 2.0, 1.0)
        self.angles = np.linspace(0.0, 2.0 * math.pi, rays, endpoint=False)
        self._distances = np.ascontiguousarray(model.distance(self.radii), float)
        self._cos, self._sin = np.cos(self.angles), np.sin(self.angles)
        # A crossing is about as wide as a line at that range: a much longer run is a ray grazing
        # a line (its midpoint is not on the line's centre) and is rejected.
        metres_per_px = np.gradient(self._distances)
        self._max_run = np.ascontiguousarray(np.minimum(2.5 * line_width / metres_per_px + 3.0, max_run_px), float)
        # The crossings' output buffers (at most one a sample).
        self._found_rays = np.empty(rays * self.radii.size, np.int64)
        self._found_centres = np.empty(rays * self.radii.size, float)
        self._found_points = np.empty((rays * self.radii.size, 2), float)
        self._body_rays: BodyRays | None = None  # where the body's edge is looked for (track_center)
        self._place_rays(self.center)

    def _pixels(self, center: tuple[float, float], radii: NDArray) -> NDArray:
        """Flat pixel indices (rays, len(radii)) of the rays around ``center``."""
        height, width = self.model.image_size
        alpha = -(self.angles[:, None] - self.model.angle_offset_rad)
        u = np.clip(np.rint(center[0] + radii * np.cos(alpha)).astype(int), 0, width - 1)
        v = np.clip(np.rint(center[1] + radii * np.sin(alpha)).astype(int), 0, height - 1)
        return v * width + u

    def _place_rays(self, center: tuple[float, float]) -> None:
        self.center = center
        pixels = self._pixels(center, self.radii)
        read = [pixels.ravel()]
        if self.track_center:
            self._body_rays = BodyRays.around(center, self.model.inner_px, len(self.angles), self.model.image_size)
            read.append(self._body_rays.pixels.ravel())
        self._read = np.unique(np.concatenate(read))
        self._ray_pixels = np.ascontiguousarray(pixels, dtype=np.int64)  # (rays, samples)

    def pixels_read(self) -> NDArray:
        """The flat indices (row-major, ``v * width + u``) of every pixel the next :meth:`extract`
        reads: its rays, and the body's edge rays when it tracks the centre. The same array
        object until the rays move. A frame that is right at these pixels gives the same
        points whatever the others hold (the simulated camera renders only these)."""
        return self._read

    def _track_center(self, frame: NDArray) -> None:
        """Re-centre the rays on the body's edge circle (:func:`localization.mirror.body_circle`)."""
        fit = body_circle(frame, self.center, self.model.inner_px, len(self.angles), body_rays=self._body_rays)
        if fit is None:
            return
        cu, cv, _ = fit
        moved = math.hypot(cu - self.model.center_px[0], cv - self.model.center_px[1])
        if moved > 0.1 * self.model.inner_px + 10.0:
            return  # implausible: keep the current centre
        if math.hypot(cu - self.center[0], cv - self.center[1]) > 0.5:
            self._place_rays((cu, cv))

    def extract(self, frame: NDArray) -> NDArray:
        """Line points (N, 2) [m] in the robot frame; raises :class:`BadFrame` for unusable frames.

        Each crossing's centre (:meth:`crossings`) at its ground distance (the camera model's,
        linear between samples) along its ray's angle; those beyond the horizon (an infinite
        distance) are dropped, and more than ``max_points`` are evenly thinned."""
        _, found = self._scan(frame)
        result = self._found_points[:found].copy()
        if len(result) > self.max_points:
            result = result[np.linspace(0, len(result) - 1, self.max_points).astype(int)]
        return result

    def crossings(self, frame: NDArray) -> tuple[NDArray, NDArray]:
        """(ray index, centre of the white run as a sample index along the ray) of each crossing.

        The sample index i is at pixel radius ``self.radii[0] + i`` from ``self.center``.
        """
        count, _ = self._scan(frame)
        return self._found_rays[:count].copy(), self._found_centres[:count].copy()

    def _scan(self, frame: NDArray) -> tuple[int, int]:
        """The frame's crossings and their points into this extractor's buffers (their counts);
        the brightness of its ray samples; every ``center_interval`` frames, the mirror centre."""
        height, width = self.model.image_size
        if frame is None:
            raise BadFrame("no frame")
        if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8 or frame.shape != (height, width, 3):
            raise BadFrame(f"expected a {height}×{width} BGR uint8 frame, got {getattr(frame, 'shape', type(frame))}")
        # A mirror does not move between frames: every Nth frame is enough to track it, and the
        # rays it moves are read from the next frame on (this one's are read: pixels_read holds).
        ray_pixels = self._ray_pixels
        if self.track_center and self._frames % self.center_interval == 0:
            self._track_center(frame)
        self._frames += 1
        # The colour classes, the runs and their points in one C loop (localization/_kernels.c):
        # the same crossings and points as numpy's and OpenCV's arrays gave (a test compares
        # them), in one call where those took two dozen, each run cold after the thread's sleep.
        c = self.colors
        crossings, points, self.brightness = _kernels.crossings(
            np.ascontiguousarray(frame), ray_pixels, ray_pixels.shape[0], ray_pixels.shape[1],
            c.white_min, c.white_max_spread, c.green_min, c.green_margin, self._max_run, self.gap_px,
            self._distances, self._cos, self._sin, self._found_rays, self._found_centres, self._found_points,
        )  # fmt: skip
        return crossings, points
