"""Reading a formation from TOML (``Formation.load``); the format, with the paper's formation::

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
from typing import TYPE_CHECKING

from robot_agent.geometry.formation import (
    Formation,
    FormationError,
    SafetyLimits,
    ScheduleEntry,
    Shape,
)
from robot_agent.toml_reader import ConfigError, Table, load_toml

if TYPE_CHECKING:
    from robot_agent.geometry.path import Path

_WINDOW_KEY = re.compile(r"^([1-9][0-9]*)\.([pq])$")


def read_formation_file(
    file: str | FilePath, path: Path | None = None, limits: SafetyLimits | None = None
) -> Formation:
    """Parse and validate a formation file; with ``path``, also check it on that path."""
    table = load_toml(file)
    formation = formation_from_table(table)
    if path is not None:
        try:
            formation.check(path, limits)
        except FormationError as exc:
            raise ConfigError(table.file, None, f"formation {formation.name!r} on {path.name}: {exc}") from None
    return formation


def formation_from_table(table: Table) -> Formation:
    """A :class:`Formation` from a parsed TOML table (a whole file or a ``[formation]`` table)."""
    name = table.string("name", "formation")
    version = table.integer("version", 1, minimum=0)
    shapes_table = table.table("shapes")
    if not len(shapes_table):
        raise shapes_table.error(None, "at least one shape is needed")
    shapes = {}
    for shape_name in shapes_table:
        shape_table = shapes_table.table(shape_name)
        offsets = {}
        for key in shape_table:
            if not key.isdigit() or int(key) < 1:
                raise shape_table.error(key, "follower ids are positive integers (1, 2, ...)")
            p, q = shape_table.numbers(key, length=2)
            offsets[int(key)] = (p, q)
        shape_table.finish()
        shapes[shape_name] = Shape(shape_name, offsets)
    shapes_table.finish()

    schedule = []
    entries = table.tables("schedule")
    if not entries:
        raise table.error("schedule", "at least one entry is needed (the starting shape)")
    for index, entry in enumerate(entries):
        shape = entry.string("shape")
        if shape not in shapes:
            raise entry.error("shape", f"unknown shape {shape!r}; defined: {', '.join(shapes)}")
        window = None
        windows: dict[tuple[int, str], tuple[float, float]] = {}
        if index == 0:
            if entry.has("window"):
                raise entry.error("window", "the first entry is the starting shape and has no window")
        else:
            window = _window(entry, "window")
            sub = entry.table("windows", optional=True)
            for key in sub:
                match = _WINDOW_KEY.match(key)
                if match is None:
                    raise sub.error(key, 'expected a key like "2.p" or "1.q"')
                sub_window = _window(sub, key)
                if not (window[0] <= sub_window[0] and sub_window[1] <= window[1]):
                    raise sub.error(key, f"must lie inside the entry's window {list(window)}")
                windows[(int(match.group(1)), match.group(2))] = sub_window
            sub.finish()
        entry.finish()
        schedule.append(ScheduleEntry(shape, window, windows))
    table.finish()
    try:
        return Formation(name, shapes, schedule, version)
    except FormationError as exc:
        raise ConfigError(table.file, None, str(exc)) from None


def _window(table: Table, key: str) -> tuple[float, float]:
    start, end = table.numbers(key, length=2)
    if start < 0.0:
        raise table.error(key, f"must start at s_c >= 0, got {start:g}")
    if not end > start:
        raise table.error(key, f"must increase, got [{start:g}, {end:g}]")
    return start, end
