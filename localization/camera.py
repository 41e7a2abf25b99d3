"""The omnidirectional (catadioptric) camera model: pixels ↔ ground points in the robot frame.

The mirror's centre is at ``center_px`` = (cx, cy) in the image; a pixel at radius r from it
and image angle α (atan2 of the image offset, image y pointing down) sees the ground at the
distance d(r) given by a monotonic table (calibrated), in the robot-frame direction

    φ = -α + angle_offset

(the image is mirrored: a point to the robot's left appears on the image's other side). Only the
ring ``inner_px`` < r < ``outer_px`` is useful: inside is the robot's own body, outside the
mirror's rim. Stored in a camera file (``robot_agent.config.camera_file``, written by ``omni-calibrate
camera``, which adds the ``[colors]`` it learned)::

    center_px = [240.0, 240.0]
    angle_offset_rad = 0.0
    image_size = [480, 480]
    [radial]
    pixel_radius = [40.0, 60.0, ...]
    ground_distance_m = [0.25, 0.4, ...]
    [mask]
    inner_px = 42.0
    outer_px = 228.0

Units: pixels, metres, radians; robot frame x forward, y left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray


def default_radial_table() -> tuple[NDArray, NDArray]:
    """A plausible mirror: d(r) = 0.25 + 1.8 ln(1 / (1 - (r - 40) / 200)) m, r = 40 … 228 px."""
    r = np.linspace(40.0, 228.0, 48)
    d = 0.25 + 1.8 * np.log(1.0 / (1.0 - (r - 40.0) / 200.0))
    return r, d


@dataclass(frozen=True)
class CameraModel:
    """See the module docstring. ``pixel_radius`` and ``ground_distance_m`` increase together."""

    center_px: tuple[float, float] = (240.0, 240.0)
    pixel_radius: tuple[float, ...] = field(default_factory=lambda: tuple(default_radial_table()[0]))
    ground_distance_m: tuple[float, ...] = field(default_factory=lambda: tuple(default_radial_table()[1]))
    angle_offset_rad: float = 0.0
    inner_px: float = 42.0
    outer_px: float = 228.0
    image_size: tuple[int, int] = (480, 480)

    def __post_init__(self) -> None:
        r, d = np.asarray(self.pixel_radius, float), np.asarray(self.ground_distance_m, float)
        if r.shape != d.shape or r.size < 2:
            raise ValueError("the radial table needs two arrays of equal length >= 2")
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(d))):
            raise ValueError("the radial table must be finite")
        if np.any(np.diff(r) <= 0) or np.any(np.diff(d) <= 0):
            raise ValueError("the radial table must increase strictly (a monotonic mirror mapping)")
        if not 0.0 <= self.inner_px < self.outer_px:
            raise ValueError("mask radii must satisfy 0 <= inner_px < outer_px")

    # -- mapping ------------------------------------------------------------------------------
    def distance(self, radius_px: ArrayLike) -> NDArray:
        """Ground distance [m] seen at pixel radius ``radius_px`` (nan outside the table)."""
        r = np.asarray(radius_px, float)
        out = np.interp(r, self.pixel_radius, self.ground_distance_m, left=np.nan, right=np.nan)
        return out

    def radius(self, distance_m: ArrayLike) -> NDArray:
        """Pixel radius at which ground distance ``distance_m`` appears (nan outside the table)."""
        return np.interp(
            np.asarray(distance_m, float), self.ground_distance_m, self.pixel_radius, left=np.nan, right=np.nan
        )

    def pixel_to_robot(self, u: ArrayLike, v: ArrayLike) -> tuple[NDArray, NDArray]:
        """Ground point (x, y) [m] in the robot frame seen at pixel (u, v) (nan where none)."""
        du, dv = np.asarray(u, float) - self.center_px[0], np.asarray(v, float) - self.center_px[1]
        radius = np.hypot(du, dv)
        distance = np.where((radius > self.inner_px) & (radius < self.outer_px), self.distance(radius), np.nan)
        phi = -np.arctan2(dv, du) + self.angle_offset_rad
        return distance * np.cos(phi), distance * np.sin(phi)

    def ray_pixels(self, angle_rad: float, radii_px: ArrayLike) -> tuple[NDArray, NDArray]:
        """Pixel coordinates (u, v) along the image ray that looks towards robot angle ``angle_rad``."""
        alpha = -(angle_rad - self.angle_offset_rad)
        r = np.asarray(radii_px, float)
        return self.center_px[0] + r * math.cos(alpha), self.center_px[1] + r * math.sin(alpha)

    def with_changes(self, center_shift_px=(0.0, 0.0), radial_scale: float = 1.0) -> CameraModel:
        """A perturbed copy (a mirror bumped by a few pixels, a 3 % different mapping): for tests."""
        return CameraModel(
            center_px=(self.center_px[0] + center_shift_px[0], self.center_px[1] + center_shift_px[1]),
            pixel_radius=self.pixel_radius,
            ground_distance_m=tuple(d * radial_scale for d in self.ground_distance_m),
            angle_offset_rad=self.angle_offset_rad,
            inner_px=self.inner_px,
            outer_px=self.outer_px,
            image_size=self.image_size,
        )
