"""Reading a path from a file (:func:`read_path_file`) or from a ``[path]`` table of a fleet file.

CSV files hold waypoints, one ``x,y`` pair [m] per line (an optional header line, ``#``
comments). The path is closed when the last point repeats the first, open otherwise.

TOML files (or tables) name a curve::

    curve = "lemniscate"     # the paper's eq. 16
    a = 2.3                  # half-width [m]
    center = [0.0, 0.0]      # [m], optional

    curve = "circle"         # radius = 1.5, center = [...]
    curve = "ellipse"        # a = 2.0, b = 1.0, center = [...]

    curve = "waypoints"      # a C2 cubic spline through the points
    closed = true
    points = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]]   # or: file = "track.csv"

Every error is a :class:`ConfigError` naming the file and the key.
"""

from __future__ import annotations

from pathlib import Path as FilePath
from typing import Annotated, Literal

import numpy as np
from msgspec import Meta

from robot_agent.config.toml_reader import ConfigError, Place, Schema, decode, given_keys, read_config_bytes, read_toml
from robot_agent.geometry import curves
from robot_agent.geometry.path import Path

CURVES = ("lemniscate", "circle", "ellipse", "waypoints")
BUILTIN_PATHS = {"lemniscate": FilePath(__file__).resolve().parent.parent / "data" / "paths" / "lemniscate.toml"}
"""Paths shipped with the package, by name."""
_KEYS = {
    "lemniscate": {"a", "center"},
    "circle": {"radius", "center"},
    "ellipse": {"a", "b", "center"},
    "waypoints": {"closed", "points", "file"},
}
"""The keys each curve takes besides ``curve``."""


class PathTable(Schema, frozen=True):
    """A path file, or the ``[path]`` table of a fleet file: a ``curve`` with its keys; in a fleet
    file also ``file`` (a path file) or ``builtin`` in place of them."""

    curve: Literal[CURVES] | None = None  # type: ignore[valid-type]
    a: Annotated[float, Meta(gt=0.0, description="lemniscate: half-width (2.3); ellipse: x semi-axis [m]")] | None = (
        None
    )
    b: Annotated[float, Meta(gt=0.0, description="ellipse: y semi-axis [m]")] | None = None
    radius: Annotated[float, Meta(gt=0.0, description="circle: radius [m]")] | None = None
    center: Annotated[tuple[float, float], Meta(description="the curve's centre [m] (default 0, 0)")] | None = None
    closed: Annotated[bool, Meta(description="waypoints: the path closes on itself")] | None = None
    points: Annotated[list[tuple[float, float]], Meta(description="waypoints: [x, y] pairs [m]")] | None = None
    file: (
        Annotated[str, Meta(description="waypoints: a CSV of x,y lines; [path] of a fleet file: a path file")] | None
    ) = None
    builtin: Literal[tuple(BUILTIN_PATHS)] | None = None  # type: ignore[valid-type]


def read_path_file(file: str | FilePath) -> Path:
    """A path from a ``.csv`` waypoint file or a ``.toml`` path file."""
    file = FilePath(file)
    if file.suffix.lower() == ".csv":
        return _csv_path(file, closed=None)
    if file.suffix.lower() == ".toml":
        place = Place(file)
        table = decode(read_toml(file), PathTable, place)
        if table.builtin is not None:
            raise place.error("builtin", "a key of a fleet file's [path], not of a path file")
        return path_from_table(table, place)
    raise ConfigError(file, None, "unknown path file type; expected .csv (waypoints) or .toml")


def path_from_table(table: PathTable, place: Place) -> Path:
    """A path from a decoded path table (a whole path file or a curve in a ``[path]`` table)."""
    if table.curve is None:
        raise place.error("curve", "missing")
    for key in sorted(set(given_keys(table)) - {"curve"} - _KEYS[table.curve]):
        raise place.error(key, f"not a key of curve {table.curve!r}")
    try:
        if table.curve == "waypoints":
            return _waypoint_path(table, place)
        center = table.center or (0.0, 0.0)
        if table.curve == "lemniscate":
            return Path(curves.lemniscate(2.3 if table.a is None else table.a, center))
        if table.curve == "circle":
            return Path(curves.circle(_needed(table.radius, "radius", place), center))
        return Path(curves.ellipse(_needed(table.a, "a", place), _needed(table.b, "b", place), center))
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise place.error(None, str(exc)) from None


def _needed(value: float | None, key: str, place: Place) -> float:
    if value is None:
        raise place.error(key, "missing")
    return value


def _waypoint_path(table: PathTable, place: Place) -> Path:
    if table.closed is None:
        raise place.error("closed", "missing")
    if (table.file is None) == (table.points is None):
        raise place.error("points", "give either 'points' or 'file' for a waypoint path")
    if table.file is not None:
        return _csv_path(place.file_path(table.file), table.closed)
    try:
        return Path.from_waypoints(np.array(table.points, dtype=float).reshape(-1, 2), table.closed)
    except ValueError as exc:
        raise place.error("points", str(exc)) from None


def _csv_path(file: FilePath, closed: bool | None) -> Path:
    try:
        text = read_config_bytes(file).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(file, None, f"cannot read waypoints ({exc})") from None
    try:
        points = curves.read_waypoints_csv(text)
        if closed is None:
            closed = len(points) > 2 and bool(np.allclose(points[0], points[-1], atol=1e-9))
        return Path.from_waypoints(points, closed, name=file.stem)
    except ValueError as exc:
        raise ConfigError(file, None, str(exc)) from None
