"""Reading a formation from TOML (:func:`read_formation_file`); the format, with the paper's formation::

    name = "paper"
    version = 1                      # formation version, carried in the leader's plan

    [shapes.triangle]                # follower id = [p, q] in metres (p < 0: behind C, q > 0: left)
    1 = [-0.7, 0.5]
    2 = [-0.7, -0.5]

    [shapes.column]
    1 = [-0.7, 0.0]
    2 = [-1.4, 0.0]

    [[schedule]]
    shape = "triangle"               # the first entry: the shape from s_c = 0

    [[schedule]]
    shape = "column"
    window = [6.2, 9.2]              # change over this range of the leader's arc length s_c [m]
    [schedule.windows]               # optional: sub-windows per "<follower>.<p|q>"
    "2.p" = [6.2, 7.7]
    "1.q" = [7.7, 9.2]
    "2.q" = [7.7, 9.2]

Every error is a :class:`ConfigError` naming the file and the key.
"""

from __future__ import annotations

import re
from pathlib import Path as FilePath
from typing import TYPE_CHECKING, Annotated, Literal

import msgspec
from msgspec import Meta

from robot_agent.config.toml_reader import ConfigError, Place, Schema, decode, read_toml
from robot_agent.geometry.formation import (
    Formation,
    FormationError,
    SafetyLimits,
    ScheduleEntry,
    Shape,
)

if TYPE_CHECKING:
    from robot_agent.geometry.path import Path

_WINDOW_KEY = re.compile(r"^([1-9][0-9]*)\.([pq])$")
Window = Annotated[tuple[float, float], Meta(description="[start, end] of the leader's arc length s_c [m]")]
Offset = Annotated[tuple[float, float], Meta(description="[p, q] [m]: p < 0 behind C, q > 0 to the left")]


class ScheduleTable(Schema, frozen=True):
    """One ``[[schedule]]`` entry: change to ``shape`` over ``window`` (the first: the start shape)."""

    shape: str
    window: Window | None = None
    windows: Annotated[dict[str, Window], Meta(description='sub-windows per "<follower>.<p|q>"')] = msgspec.field(
        default_factory=dict
    )


class FormationTable(Schema, frozen=True):
    """A formation file, or the ``[formation]`` table of a fleet file (there also ``file``, a
    formation file, or ``builtin`` in place of the formation's keys)."""

    name: str | None = None
    version: Annotated[int, Meta(ge=0, description="carried in the leader's plan")] | None = None
    shapes: Annotated[dict[str, dict[str, Offset]], Meta(description="shape name: {follower id: [p, q]}")] | None = None
    schedule: list[ScheduleTable] | None = None
    file: Annotated[str, Meta(description="[formation] of a fleet file: a formation file")] | None = None
    builtin: Literal[tuple(BUILTIN_FORMATIONS)] | None = None  # type: ignore[valid-type]


_DATA = FilePath(__file__).resolve().parent.parent / "data" / "formations"
BUILTIN_FORMATIONS = {name: _DATA / f"{name}.toml" for name in ("paper", "four", "six", "ten", "twenty")}


def paper_formation() -> Formation:
    """The paper's experiment (Figs. 2, 6): triangle → column → triangle.

    Triangle: F1 (p, q) = (-0.7, +0.5) m, F2 (-0.7, -0.5) m. Column: F1 (-0.7, 0), F2 (-1.4, 0).
    Triangle for s_c < 6.2 m; over 6.2-9.2 m to the column, F2 dropping back first
    (6.2-7.7 m) and then both closing in (7.7-9.2 m); column until 12.7 m; over 12.7-15.8 m
    back to the triangle, both opening out first (12.7-14.25 m) and then F2 moving up
    (14.25-15.8 m); triangle afterwards. At 0.4 m/s these are Fig. 6's times.

    It is read from the packaged ``robot_agent/data/formations/paper.toml``, which is also
    the documented example of the file format.
    """
    return read_formation_file(BUILTIN_FORMATIONS["paper"])


def read_formation_file(
    file: str | FilePath, path: Path | None = None, limits: SafetyLimits | None = None
) -> Formation:
    """Parse and validate a formation file; with ``path``, also check it on that path."""
    place = Place(FilePath(file))
    table = decode(read_toml(file), FormationTable, place)
    for key in ("file", "builtin"):
        if getattr(table, key) is not None:
            raise place.error(key, "a key of a fleet file's [formation], not of a formation file")
    formation = formation_from_table(table, place)
    if path is not None:
        try:
            formation.check(path, limits)
        except FormationError as exc:
            raise ConfigError(place.file, None, f"formation {formation.name!r} on {path.name}: {exc}") from None
    return formation


def formation_from_table(table: FormationTable, place: Place) -> Formation:
    """A :class:`Formation` from a decoded formation table (a whole file or a ``[formation]`` table)."""
    if table.shapes is None:
        raise place.error("shapes", "missing")
    if not table.shapes:
        raise place.error("shapes", "at least one shape is needed")
    shapes = {}
    for shape_name, offsets in table.shapes.items():
        for key in offsets:
            if not key.isdigit() or int(key) < 1:
                raise place.at(f"shapes.{shape_name}").error(key, "follower ids are positive integers (1, 2, ...)")
        shapes[shape_name] = Shape(shape_name, {int(key): offset for key, offset in offsets.items()})
    if table.schedule is None:
        raise place.error("schedule", "missing")
    if not table.schedule:
        raise place.error("schedule", "at least one entry is needed (the starting shape)")
    schedule = []
    for index, entry in enumerate(table.schedule):
        at = place.at(f"schedule[{index}]")
        if entry.shape not in shapes:
            raise at.error("shape", f"unknown shape {entry.shape!r}; defined: {', '.join(shapes)}")
        windows: dict[tuple[int, str], tuple[float, float]] = {}
        if index == 0:
            if entry.window is not None:
                raise at.error("window", "the first entry is the starting shape and has no window")
            if entry.windows:
                raise at.error("windows", "the first entry is the starting shape and has no windows")
        else:
            if entry.window is None:
                raise at.error("window", "missing")
            window = _window(entry.window, at, "window")
            for key, value in entry.windows.items():
                match = _WINDOW_KEY.match(key)
                if match is None:
                    raise at.at("windows").error(key, 'expected a key like "2.p" or "1.q"')
                sub_window = _window(value, at.at("windows"), key)
                if not (window[0] <= sub_window[0] and sub_window[1] <= window[1]):
                    raise at.at("windows").error(key, f"must lie inside the entry's window {list(window)}")
                windows[(int(match.group(1)), match.group(2))] = sub_window
        schedule.append(ScheduleEntry(entry.shape, entry.window, windows))
    name = "formation" if table.name is None else table.name
    try:
        return Formation(name, shapes, schedule, 1 if table.version is None else table.version)
    except FormationError as exc:
        raise ConfigError(place.file, None, str(exc)) from None


def _window(window: tuple[float, float], place: Place, key: str) -> tuple[float, float]:
    start, end = window
    if start < 0.0:
        raise place.error(key, f"must start at s_c >= 0, got {start:g}")
    if not end > start:
        raise place.error(key, f"must increase, got [{start:g}, {end:g}]")
    return start, end
