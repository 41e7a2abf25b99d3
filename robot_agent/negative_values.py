"""Poses on the command line, and values that start with "-" (a pose at negative x, say), taken
as values.

argparse reads ``--start-pose -1.2,0.5,0`` as an option followed by an unknown option, since
"-1.2,0.5,0" is not a plain negative number; ``--start-pose=-1.2,0.5,0`` it reads as meant.
:func:`join_negative_values` rewrites the first form into the second for the options named, and
:func:`negative_positionals` keeps such a value in a positional place (``omni-fleet place 2
-1.2,0.5,0``) from being read as an option, so that what a user types works either way.
:func:`pose_argument` is the type of every X,Y,THETA argument of the tools.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Collection


def pose_argument(text: str) -> tuple[float, float, float]:
    """``X,Y,THETA`` (m, m, rad; leading spaces allowed) as a pose; argparse's error otherwise."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected X,Y,THETA (m, m, rad), got {text.strip()!r}")
    x, y, theta = values
    return x, y, theta


def _negative_value(text: str) -> bool:
    return text.startswith("-") and text[1:].lstrip(".")[:1].isdigit()


def negative_positionals(argv: list[str]) -> list[str]:
    """``argv`` with each list of numbers that starts with "-" (``-1.2,0.5,0``) given a leading
    space, which argparse does not take for an option's prefix; :func:`pose_argument` reads it."""
    return [f" {arg}" if _negative_value(arg) and "," in arg else arg for arg in argv]


def join_negative_values(argv: list[str], options: Collection[str]) -> list[str]:
    """``argv`` with each of ``options`` followed by a value that starts with "-" and a digit
    (or "-." and a digit) joined to it as ``OPTION=VALUE``; everything else unchanged."""
    joined, index = [], 0
    while index < len(argv):
        value = argv[index + 1] if index + 1 < len(argv) else ""
        if argv[index] in options and _negative_value(value):
            joined.append(f"{argv[index]}={value}")
            index += 2
        else:
            joined.append(argv[index])
            index += 1
    return joined
