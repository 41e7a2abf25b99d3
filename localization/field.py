"""The soccer field the robots localize on: its lines, a raster of them, and the likelihood field.

Frame: the field's centre is the world origin, x along the long side (towards a goal), y to the
left; metres. The default is the RoboCup Middle Size League field (18 m × 12 m, 0.125 m lines,
centre circle of radius 2 m, penalty areas 2.25 m × 6.5 m, goal areas 0.75 m × 3.5 m), on which
the paper's path (the lemniscate, ±2.3 m) lies centred.

The lines are drawn once into a grid of ``resolution`` (≤ 2 cm); ``cv2.distanceTransform`` then
gives, for every cell, the distance to the nearest line centre: the likelihood field of MCL. The
same grid tells the simulated camera where the white paint is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class FieldDimensions:
    """Field geometry [m] (defaults: RoboCup MSL)."""

    length: float = 18.0
    width: float = 12.0
    line_width: float = 0.125
    center_circle_radius: float = 2.0
    penalty_area_depth: float = 2.25
    penalty_area_width: float = 6.5
    goal_area_depth: float = 0.75
    goal_area_width: float = 3.5
    border: float = 1.0  # floor beyond the outer lines that the camera can see

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"field {name} must be > 0 m, got {value}")
        if self.penalty_area_width >= self.width or self.goal_area_width >= self.penalty_area_width:
            raise ValueError("field areas must nest: goal area < penalty area < field width")


class Field:
    """The lines of a field as segments and circles, rasterized once, with the likelihood field."""

    def __init__(self, dimensions: FieldDimensions | None = None, resolution: float = 0.02) -> None:
        if not 0.0 < resolution <= 0.02:
            raise ValueError("the field grid resolution must be in (0, 0.02] m")
        self.dimensions = d = dimensions or FieldDimensions()
        self.resolution = resolution
        half_l, half_w = d.length / 2.0, d.width / 2.0
        segments = [
            ((-half_l, -half_w), (half_l, -half_w)),
            ((-half_l, half_w), (half_l, half_w)),
            ((-half_l, -half_w), (-half_l, half_w)),
            ((half_l, -half_w), (half_l, half_w)),
            ((0.0, -half_w), (0.0, half_w)),  # halfway line
        ]
        for side in (-1.0, 1.0):
            goal_line = side * half_l
            for depth, width in ((d.penalty_area_depth, d.penalty_area_width), (d.goal_area_depth, d.goal_area_width)):
                inner = goal_line - side * depth
                segments += [
                    ((goal_line, -width / 2), (inner, -width / 2)),
                    ((goal_line, width / 2), (inner, width / 2)),
                    ((inner, -width / 2), (inner, width / 2)),
                ]
        self.segments = segments
        self.circles = [((0.0, 0.0), d.center_circle_radius)]
        # Raster: cell (row, col) covers x = x0 + col·res, y = y0 + row·res.
        self.x0, self.y0 = -half_l - d.border, -half_w - d.border
        cols = int(math.ceil((d.length + 2 * d.border) / resolution)) + 1
        rows = int(math.ceil((d.width + 2 * d.border) / resolution)) + 1
        centre_lines = np.full((rows, cols), 255, np.uint8)  # 0 on the line centres
        paint = np.zeros((rows, cols), np.uint8)  # 255 where the lines are painted
        thickness = max(1, int(round(d.line_width / resolution)))
        for start, end in segments:
            a, b = self._cell(start), self._cell(end)
            cv2.line(centre_lines, a, b, 0, 1)
            cv2.line(paint, a, b, 255, thickness)
        for centre, radius in self.circles:
            c = self._cell(centre)
            cv2.circle(centre_lines, c, int(round(radius / resolution)), 0, 1)
            cv2.circle(paint, c, int(round(radius / resolution)), 255, thickness)
        distance = cv2.distanceTransform(centre_lines, cv2.DIST_L2, 5)
        self.distance = distance.astype(np.float32) * resolution  # [m] to the nearest line centre
        self.paint = paint > 0
        self.shape = (rows, cols)

    def _cell(self, point: tuple[float, float]) -> tuple[int, int]:
        return (int(round((point[0] - self.x0) / self.resolution)), int(round((point[1] - self.y0) / self.resolution)))

    def indices(self, x: ArrayLike, y: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """(row, col, inside) of world points [m]; outside points get clipped indices."""
        col = np.rint((np.asarray(x) - self.x0) / self.resolution).astype(np.int32)
        row = np.rint((np.asarray(y) - self.y0) / self.resolution).astype(np.int32)
        inside = (row >= 0) & (row < self.shape[0]) & (col >= 0) & (col < self.shape[1])
        return np.clip(row, 0, self.shape[0] - 1), np.clip(col, 0, self.shape[1] - 1), inside

    def distance_to_lines(self, x: ArrayLike, y: ArrayLike, outside: float = 1.0) -> NDArray:
        """Distance [m] from world points to the nearest line centre (``outside`` beyond the grid)."""
        row, col, inside = self.indices(x, y)
        return np.where(inside, self.distance[row, col], outside)

    def is_painted(self, x: ArrayLike, y: ArrayLike) -> NDArray:
        row, col, inside = self.indices(x, y)
        return inside & self.paint[row, col]

    def on_carpet(self, x: ArrayLike, y: ArrayLike) -> NDArray:
        """Inside the outer lines plus the border around them (the green area)."""
        d = self.dimensions
        x, y = np.asarray(x), np.asarray(y)
        return (np.abs(x) <= d.length / 2 + d.border) & (np.abs(y) <= d.width / 2 + d.border)
