"""Command-line values that start with "-" (a pose at negative x, say), taken as values.

argparse reads ``--start-pose -1.2,0.5,0`` as an option followed by an unknown option, since
"-1.2,0.5,0" is not a plain negative number; ``--start-pose=-1.2,0.5,0`` it reads as meant.
:func:`join_negative_values` rewrites the first form into the second for the options named, so
that what a user types works either way.
"""

from __future__ import annotations

from collections.abc import Collection


def join_negative_values(argv: list[str], options: Collection[str]) -> list[str]:
    """``argv`` with each of ``options`` followed by a value that starts with "-" and a digit
    (or "-." and a digit) joined to it as ``OPTION=VALUE``; everything else unchanged."""
    joined, index = [], 0
    while index < len(argv):
        value = argv[index + 1] if index + 1 < len(argv) else ""
        if argv[index] in options and value.startswith("-") and value[1:].lstrip(".")[:1].isdigit():
            joined.append(f"{argv[index]}={value}")
            index += 2
        else:
            joined.append(argv[index])
            index += 1
    return joined
