"""The soccer field the robots localize on: its lines, a raster of them, and the likelihood field.

Frame: the field's centre is the world origin, x along the long side (towards a goal), y to the
left; metres. The default is the RoboCup Middle Size League field (18 m × 12 m, 0.125 m lines,
centre circle of radius 2 m, penalty areas 2.25 m × 6.5 m, goal areas 0.75 m × 3.5 m), on which
the paper's path (the lemniscate, ±2.3 m) lies centred.

The lines are evaluated once on a grid of ``resolution`` (≤ 2 cm): for every cell centre, the
distance to the nearest line centre (the likelihood field of MCL), and whether it is painted
(within half a line width of a centre: the white paint the simulated camera shows). Within
``EXACT_REACH`` of a line the distance is computed from the segments and circles themselves;
beyond, where every line point is as unlikely as any other, ``cv2.distanceTransform`` of the
rasterized centres gives it to within a cell. Drawn and transformed as a raster everywhere, the
centre circle came out about a centimetre off its radius, and MCL pulled a robot near it by as
much.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

EXACT_REACH = 1.0  # m: within it of a line, the likelihood field is exact (5 σ at MCL's longest range)
MAX_RESOLUTION = 0.02  # m: the coarsest grid of the field (and its default)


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

    def __init__(self, dimensions: FieldDimensions | None = None, resolution: float = MAX_RESOLUTION) -> None:
        if not 0.0 < resolution <= MAX_RESOLUTION:
            raise ValueError(f"the field grid resolution must be in (0, {MAX_RESOLUTION}] m")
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
        # Raster: cell (row, col) is centred on x = x0 + col·res, y = y0 + row·res.
        self.x0, self.y0 = -half_l - d.border, -half_w - d.border
        cols = int(math.ceil((d.length + 2 * d.border) / resolution)) + 1
        rows = int(math.ceil((d.width + 2 * d.border) / resolution)) + 1
        self.shape = (rows, cols)
        self.distance = self._far_distance()  # [m] to the nearest line centre
        for start, end in segments:
            self._exact_segment(start, end)
        for centre, radius in self.circles:
            self._exact_circle(centre, radius)
        self.paint = self.distance <= d.line_width / 2

    def _far_distance(self) -> NDArray:
        """Distances [m] of the rasterized line centres' distance transform (exact to the raster,
        so within about a cell of the lines' own), never below ``EXACT_REACH``: within it,
        :meth:`_exact_segment` and :meth:`_exact_circle` write the exact distances."""
        centres = np.full(self.shape, 255, np.uint8)  # 0 on the line centres
        for start, end in self.segments:
            cv2.line(centres, self._cell(start), self._cell(end), 0, 1)
        for centre, radius in self.circles:
            cv2.circle(centres, self._cell(centre), int(round(radius / self.resolution)), 0, 1)
        far = cv2.distanceTransform(centres, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * self.resolution
        return np.maximum(far, EXACT_REACH).astype(np.float32)

    def _near(self, low: tuple[float, float], high: tuple[float, float]) -> tuple[NDArray, NDArray, NDArray]:
        """The cells within ``EXACT_REACH`` of the box ``low``-``high`` [m]: a view of
        ``self.distance`` over them, and their centres' x (a row) and y (a column) [m]."""
        (c0, r0) = self._cell((low[0] - EXACT_REACH, low[1] - EXACT_REACH))
        (c1, r1) = self._cell((high[0] + EXACT_REACH, high[1] + EXACT_REACH))
        r0, c0 = max(r0, 0), max(c0, 0)
        r1, c1 = min(r1 + 1, self.shape[0]), min(c1 + 1, self.shape[1])
        x = (self.x0 + self.resolution * np.arange(c0, c1))[None, :]
        y = (self.y0 + self.resolution * np.arange(r0, r1))[:, None]
        return self.distance[r0:r1, c0:c1], x, y

    def _exact_segment(self, start: tuple[float, float], end: tuple[float, float]) -> None:
        """Lower the distances near the segment ``start``-``end`` to the exact ones."""
        low = (min(start[0], end[0]), min(start[1], end[1]))
        window, x, y = self._near(low, (max(start[0], end[0]), max(start[1], end[1])))
        x, y = x - start[0], y - start[1]
        ex, ey = end[0] - start[0], end[1] - start[1]
        t = np.clip((x * ex + y * ey) / (ex * ex + ey * ey), 0.0, 1.0)
        np.minimum(window, np.hypot(x - t * ex, y - t * ey).astype(np.float32), out=window)

    def _exact_circle(self, centre: tuple[float, float], radius: float) -> None:
        """Lower the distances near the circle of ``radius`` about ``centre`` to the exact ones."""
        window, x, y = self._near((centre[0] - radius, centre[1] - radius), (centre[0] + radius, centre[1] + radius))
        exact = np.abs(np.hypot(x - centre[0], y - centre[1]) - radius)
        np.minimum(window, exact.astype(np.float32), out=window)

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
