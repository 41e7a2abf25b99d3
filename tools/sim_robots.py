"""The robots ``omni-sim`` builds: their ``[kinematics]`` tables and their drives, by name.

* ``paper``: the paper's three wheels (examples/robot.toml: δ = 30°, L_w = 0.185 m) on maxon
  EPOS4 drives;
* ``four-x``: four wheels at the corners of a square (45°, 135°, -135°, -45°), 0.185 m from the
  centre, each axle towards it (docs/wheel-geometry.md), on generic CiA 402 drives
  (``drivers/data/cia402_drive.eds``, velocities in encoder increments per second);
* ``four-plus``: four wheels on the axes (0°, 90°, 180°, -90°), likewise.

Every build has the paper's wheels (radius 0.04 m), gear (12:1), encoders (2000 increments per
motor turn) and wheel speed limit (40 rad/s: 1.6 m/s at the rim), so the builds differ in their
layout only.
"""

from __future__ import annotations

from pathlib import Path

GENERIC_EDS = Path(__file__).resolve().parent.parent / "drivers" / "data" / "cia402_drive.eds"

_DRIVE_TRAIN = {
    "wheel_radius_m": 0.04,
    "gear_ratio": 12.0,
    "encoder_counts_per_turn": 2000,
    "max_wheel_speed_rad_s": 40.0,
}
_DISTANCE_M = 0.185


def _four(angles: tuple[float, ...]) -> dict:
    return {**_DRIVE_TRAIN, "wheels": [{"angle_deg": angle, "distance_m": _DISTANCE_M} for angle in angles]}


BUILDS: dict[str, dict] = {
    "paper": {"wheel_angle_deg": 30.0, "wheel_distance_m": _DISTANCE_M, "wheel_signs": [1, 1, 1], **_DRIVE_TRAIN},
    "four-x": _four((45.0, 135.0, -135.0, -45.0)),
    "four-plus": _four((0.0, 90.0, 180.0, -90.0)),
}
"""The ``[kinematics]`` table of each build."""

_GENERIC_DRIVES = {"backend": "cia402", "dictionary": str(GENERIC_EDS), "velocity_unit": "increments_per_s"}
DRIVES: dict[str, dict] = {"paper": {"backend": "epos4"}, "four-x": _GENERIC_DRIVES, "four-plus": _GENERIC_DRIVES}
"""The ``[drives]`` keys of each build's drive make (besides node ids and timeouts)."""


def kinematics_table(build: str) -> dict:
    """A copy of build ``build``'s ``[kinematics]`` table (a :data:`BUILDS` name)."""
    table = BUILDS[build]
    return {key: ([dict(item) for item in value] if key == "wheels" else value) for key, value in table.items()}


def wheel_count(build: str) -> int:
    """How many wheels (and drives) build ``build`` has."""
    return len(BUILDS[build].get("wheels", ())) or 3


def drives_table(build: str) -> dict:
    """A copy of build ``build``'s ``[drives]`` keys of its drive make (:data:`DRIVES`)."""
    return dict(DRIVES[build])
