"""The simulated omnidirectional camera: the frame the real camera would see from a true pose.

A per-pixel ground-ray table is computed once from the camera model (which may differ from the
model the localization uses: that is how calibration is tested): for every pixel of the mirror
ring, the ground point it sees in the robot frame. Rendering a frame is then a rotation and
translation of those points and a lookup in the field raster: green carpet, white lines,
a grey floor beyond the field, the robot's own dark body in the middle, black outside the
mirror, other robots as dark discs, then image noise, blur and a brightness factor. BGR uint8.

A frame's consumer that reads only some of its pixels (the line extractor reads its rays: a
tenth of the frame) may have only those rendered (``render(pixels=...)``), as a camera reads out
a region of interest: those pixels hold exactly what the whole frame holds there (their blur's
neighbours are drawn too, and the blur is OpenCV's, bit for bit, at those pixels only: one C
loop, ``_camera_kernels.c``), the rest is black. A test compares the two pixel for pixel.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from drivers.sim import _camera_kernels
from localization.camera import CameraModel
from localization.field import Field

CARPET = np.array([40, 140, 45], np.float32)  # BGR
LINE = np.array([235, 235, 235], np.float32)
FLOOR = np.array([95, 95, 100], np.float32)
BODY = np.array([25, 25, 25], np.float32)
ROBOT = np.array([20, 20, 20], np.float32)


_NOISE_BANK = 8
PIXEL = np.dtype("V3")  # one BGR pixel as an item


class SimulatedCamera:
    """Renders frames (BGR, ``model.image_size``) from true robot poses on ``field``."""

    def __init__(
        self,
        field: Field,
        model: CameraModel | None = None,
        *,
        noise_std: float = 6.0,
        blur: bool = True,
        robot_radius: float = 0.25,
        seed: int = 0,
    ) -> None:
        self.field = field
        self.model = model or CameraModel()
        self.blur = blur
        self.robot_radius = robot_radius
        self._rng = np.random.default_rng(seed)
        height, width = self.model.image_size
        v, u = np.mgrid[0:height, 0:width].astype(np.float32)
        x, y = self.model.pixel_to_robot(u, v)
        self._valid = np.isfinite(x)
        inverse = 1.0 / field.resolution
        # The ground-ray table in field-raster cells, robot frame.
        self._x = (np.where(self._valid, x, 0.0) * inverse).astype(np.float32)
        self._y = (np.where(self._valid, y, 0.0) * inverse).astype(np.float32)
        # The field as a BGR image (one pixel per raster cell), with an extra row at the bottom:
        # column 0 black (beyond the mirror), column 1 the robot's body.
        rows, cols = field.shape
        ys = field.y0 + field.resolution * np.arange(rows)
        xs = field.x0 + field.resolution * np.arange(cols)
        grid_x, grid_y = np.meshgrid(xs, ys)
        picture = np.where(field.on_carpet(grid_x, grid_y)[..., None], CARPET, FLOOR)
        picture[field.paint] = LINE
        extra = np.zeros((1, cols, 3), np.float32)
        extra[0, 1] = BODY
        self._picture = np.vstack([picture, extra]).astype(np.uint8)
        radius = np.hypot(u - self.model.center_px[0], v - self.model.center_px[1])
        # The map of the pixels that see no ground (outside the mirror, the body): into the extra
        # row, written over the moved maps each frame with cv2.copyTo (numpy's masked copy of the
        # two maps took 3.5 times as long).
        self._special_x = np.where(radius <= self.model.inner_px, 1.0, 0.0).astype(np.float32)
        self._special_y = np.full((height, width), rows, np.float32)
        self._no_ground = (~self._valid).astype(np.uint8)
        self._origin = (field.x0, field.y0)
        # Image noise: a few noise images drawn once (as saturating +/- parts), picked per frame.
        self._noise = []
        for _ in range(_NOISE_BANK if noise_std else 0):
            noise = self._rng.normal(0.0, noise_std, (height, width, 3))
            self._noise.append((np.clip(noise, 0, 255).astype(np.uint8), np.clip(-noise, 0, 255).astype(np.uint8)))

        self._whole = _Tables(self._x, self._y, self._special_x, self._special_y, self._no_ground, self._valid)
        self._region: _Region | None = None  # the last region of interest rendered

    def render(
        self,
        pose: tuple[float, float, float],
        others: Sequence[tuple[float, float]] = (),
        brightness: float = 1.0,
        pixels: NDArray | None = None,
    ) -> NDArray:
        """The frame seen from ``pose`` (x, y, θ) [m, m, rad], world frame; with ``pixels`` (flat
        row-major indices) only those are rendered, the rest of the frame is black."""
        if pixels is None:
            frame = self._draw(self._whole, self._noise, pose, others, brightness)
            # σ = 0: OpenCV's own 3 × 3 kernel (σ 0.8, [1 2 1] / 4) on its fixed-point path,
            # half the time of the same kernel asked for by σ (within 2 grey levels of it).
            return cv2.GaussianBlur(frame, (3, 3), 0) if self.blur else frame
        if self._region is None or not self._region.covers(pixels):
            self._region = _Region.of(pixels, self._whole, self._noise, self.model.image_size)
        region = self._region
        drawn = self._draw(region.tables, region.noise, pose, others, brightness)
        frame = np.zeros((*self.model.image_size, 3), np.uint8)
        if self.blur:
            # The asked pixels blurred from the drawn ones: a quarter of the time of drawing
            # them all into the frame and blurring the whole of it, after the camera's sleep.
            _camera_kernels.blur_at(drawn, region.neighbours, region.asked_flat, frame)
        else:
            # Pixels as 3-byte items: a third of the time of assigning (N, 3) rows.
            frame.reshape(-1, 3).view(PIXEL)[:, 0][region.rendered] = drawn.reshape(-1, 3).view(PIXEL)[:, 0]
        return frame

    def _draw(
        self,
        tables: _Tables,
        noise: list[tuple[NDArray, NDArray]],
        pose: tuple[float, float, float],
        others: Sequence[tuple[float, float]],
        brightness: float,
    ) -> NDArray:
        """The pixels of ``tables`` seen from ``pose``, before the blur (an image of their shape)."""
        resolution = self.field.resolution
        c, s = math.cos(pose[2]), math.sin(pose[2])
        col0 = (pose[0] - self._origin[0]) / resolution
        row0 = (pose[1] - self._origin[1]) / resolution
        map_x = cv2.addWeighted(tables.x, c, tables.y, -s, col0)
        map_y = cv2.addWeighted(tables.x, s, tables.y, c, row0)
        cv2.copyTo(tables.special_x, tables.no_ground, map_x)
        cv2.copyTo(tables.special_y, tables.no_ground, map_y)
        frame = cv2.remap(self._picture, map_x, map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
        for ox, oy in others:
            dx = map_x - (ox - self._origin[0]) / resolution
            dy = map_y - (oy - self._origin[1]) / resolution
            disc = tables.valid & (dx * dx + dy * dy < (self.robot_radius / resolution) ** 2)
            frame[disc] = ROBOT.astype(np.uint8)
        if noise:
            positive, negative = noise[int(self._rng.integers(len(noise)))]
            frame = cv2.subtract(cv2.add(frame, positive), negative)
        if brightness != 1.0:
            frame = cv2.convertScaleAbs(frame, alpha=brightness)
        return frame


@dataclass(frozen=True)
class _Tables:
    """The ground-ray table of some pixels (an image's, or a row of chosen pixels'): field-raster
    cells (x, y) in the robot frame, the special cells and mask of the pixels that see no ground,
    the pixels that do."""

    x: NDArray
    y: NDArray
    special_x: NDArray
    special_y: NDArray
    no_ground: NDArray
    valid: NDArray


@dataclass(frozen=True)
class _Region:
    """A region of interest: the pixels asked for (``asked``), and those rendered for them
    (``rendered``: with their 3 × 3 neighbours, for the blur), with their tables and noise as
    images of whole rows of the frame's width; for the blur, the asked pixels as int64 flat
    indices (``asked_flat``) and, for each, where its 9 neighbours are among the rendered ones
    (``neighbours``, int32 (asked, 9), row by row from the upper left; OpenCV's border, reflected
    without the edge pixel, at the frame's edges)."""

    asked: NDArray
    rendered: NDArray
    tables: _Tables
    noise: list[tuple[NDArray, NDArray]]
    asked_flat: NDArray
    neighbours: NDArray

    def covers(self, pixels: NDArray) -> bool:
        return pixels is self.asked or np.array_equal(pixels, self.asked)

    @staticmethod
    def of(pixels: NDArray, whole: _Tables, noise: list[tuple[NDArray, NDArray]], size: tuple[int, int]) -> _Region:
        """The region of ``pixels`` in frames of ``size`` (height, width), from the whole frame's
        tables and noise images."""
        height, width = size
        asked = np.zeros(height * width, np.uint8)
        asked[pixels] = 1
        grown = cv2.dilate(asked.reshape(height, width), np.ones((3, 3), np.uint8))
        rendered = np.flatnonzero(grown)
        # Each asked pixel's neighbours among the rendered pixels (before the padding below).
        position = np.full(height * width, -1, np.int64)
        position[rendered] = np.arange(rendered.size)
        asked_flat = np.flatnonzero(asked)
        row, col = np.divmod(asked_flat, width)
        around = []
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                r, c = _reflect_101(row + dy, height), _reflect_101(col + dx, width)
                around.append(position[r * width + c])
        neighbours = np.ascontiguousarray(np.stack(around, axis=1), dtype=np.int32)
        # As a block of full rows (cv2.remap takes at most 32767 columns), the last pixel repeated.
        rendered = np.pad(rendered, (0, -rendered.size % width), mode="edge")

        def rows(image: NDArray) -> NDArray:
            chosen = image.reshape(height * width, *image.shape[2:])[rendered]
            return np.ascontiguousarray(chosen.reshape(-1, width, *image.shape[2:]))

        tables = _Tables(**{field.name: rows(getattr(whole, field.name)) for field in dataclasses.fields(whole)})
        noise_rows = [(rows(plus), rows(minus)) for plus, minus in noise]
        return _Region(pixels, rendered, tables, noise_rows, asked_flat, neighbours)


def _reflect_101(index: NDArray, size: int) -> NDArray:
    """Indices past an edge (-1, or ``size``) reflected about the edge pixel, as OpenCV's
    BORDER_REFLECT_101 (its blur's default border): -1 is 1, ``size`` is ``size - 2``."""
    return np.where(index < 0, -index, np.where(index >= size, 2 * (size - 1) - index, index))
