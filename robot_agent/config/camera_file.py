"""The camera file: the omnidirectional camera's model and colour classes, read and written.

``omni-calibrate camera`` writes it and the robot file's ``[camera] model`` names it; its schema
is :class:`robot_agent.config.schemas.CameraFile` (the format is in :mod:`localization.camera`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path as FilePath

import msgspec
import tomli_w

from localization.camera import CameraModel
from localization.lines import ColorClasses
from robot_agent.config.schemas import CameraFile, ColorsTable, MaskTable, RadialTable
from robot_agent.config.toml_reader import load


@dataclass(frozen=True)
class CameraCalibration:
    """What a camera file holds: the model, and the colour classes (None: the defaults)."""

    model: CameraModel
    colors: ColorClasses | None = None


def read_camera_file(file: str | FilePath) -> CameraCalibration:
    """The calibration of a camera file; a ConfigError names the file and the key."""
    table, place = load(file, CameraFile)
    radial = table.radial
    try:
        model = CameraModel(
            center_px=table.center_px,
            pixel_radius=radial.pixel_radius,
            ground_distance_m=radial.ground_distance_m,
            angle_offset_rad=table.angle_offset_rad,
            inner_px=table.mask.inner_px,
            outer_px=max(radial.pixel_radius) if table.mask.outer_px is None else table.mask.outer_px,
            image_size=table.image_size,
        )
    except ValueError as exc:
        raise place.error(None, str(exc)) from None
    colors = None if table.colors is None else ColorClasses(**msgspec.structs.asdict(table.colors))
    return CameraCalibration(model, colors)


def camera_file_text(model: CameraModel, colors: ColorClasses | None = None) -> str:
    """The TOML text of a camera file for ``model`` (and ``colors``), as ``read_camera_file`` reads it."""

    def numbers(values) -> tuple[float, ...]:
        return tuple(float(value) for value in values)

    table = CameraFile(
        center_px=(float(model.center_px[0]), float(model.center_px[1])),
        radial=RadialTable(
            pixel_radius=numbers(model.pixel_radius), ground_distance_m=numbers(model.ground_distance_m)
        ),
        angle_offset_rad=float(model.angle_offset_rad),
        image_size=(int(model.image_size[0]), int(model.image_size[1])),
        mask=MaskTable(inner_px=float(model.inner_px), outer_px=float(model.outer_px)),
        colors=None if colors is None else ColorsTable(**colors.__dict__),
    )
    return tomli_w.dumps(msgspec.to_builtins(table))
