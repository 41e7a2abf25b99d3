"""What every omni-* command line has in common, so that one learned is all learned.

- **Help**: :class:`HelpFormatter` shows each option's default after its help (unless the help
  says it already), and every parser and sub-command ends in examples (:func:`examples`), which
  ``tests/test_command_lines.py`` parses with the parser they stand in.
- **Lists** are comma lists, and an option that takes one may also be repeated
  (``--skip can,camera`` is ``--skip can --skip camera``): :func:`comma_list` with
  ``action="extend"``.
- **One name for one thing**: ``--robot`` is a robot's id, ``--camera`` a camera device (or
  frames), ``--plan-loss`` and ``--plan-latency`` what happens to leader plans. Earlier names
  are still read, saying once on standard error what the name is now
  (:func:`current_spellings`).

Standard library only: ``omni-inventory`` runs before the package is installed.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Collection, Mapping
from typing import Any, TextIO


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """argparse's help with each option's default shown (``(default: X)``), where there is one
    to show (not None, not a flag's False, not an empty list) and the help does not say it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if "default" in text or not action.option_strings or default is None or default is False:
            return text
        if default is argparse.SUPPRESS or (isinstance(default, list | tuple) and not default):
            return text
        shown = ",".join(map(str, default)) if isinstance(default, list | tuple) else "%(default)s"
        return f"{text} (default: {shown})"


def examples(*lines: str) -> str:
    """An epilog of example command lines, one per line."""
    return "examples:\n" + "\n".join(f"  {line}" for line in lines)


def new_parser(prog: str, description: str, *example_lines: str, **options: Any) -> argparse.ArgumentParser:
    """A command's parser: its help in :class:`HelpFormatter`, ending in ``example_lines``
    (``options``: more of ``ArgumentParser``'s, such as ``parents``)."""
    return argparse.ArgumentParser(
        prog=prog, description=description, epilog=examples(*example_lines), formatter_class=HelpFormatter, **options
    )


def add_command(
    commands: Any, name: str, summary: str, *example_lines: str, description: str | None = None, **options: Any
) -> argparse.ArgumentParser:
    """A sub-command of ``commands`` (``add_subparsers()``), helped as its command is
    (``options``: more of ``add_parser``'s, such as ``parents``)."""
    parser: argparse.ArgumentParser = commands.add_parser(
        name,
        help=summary,
        description=description or summary[:1].upper() + summary[1:] + ".",
        epilog=examples(*example_lines),
        formatter_class=HelpFormatter,
        **options,
    )
    return parser


def comma_list(item: Callable[[str], Any] = str, choices: Collection[str] | None = None) -> Callable[[str], list[Any]]:
    """The ``type`` of an option that takes a comma list (give it ``action="extend"``): each item
    converted by ``item`` and, with ``choices``, one of them; argparse's error otherwise."""

    def parse(text: str) -> list[Any]:
        parts = [part.strip() for part in text.split(",")]
        if not all(parts):
            raise argparse.ArgumentTypeError(f"expected a comma list without empty items, got {text!r}")
        if choices is not None:
            unknown = [part for part in parts if part not in choices]
            if unknown:
                raise argparse.ArgumentTypeError(f"{', '.join(unknown)}: not one of {', '.join(sorted(choices))}")
        converted = []
        for part in parts:
            try:
                converted.append(item(part))
            except ValueError:
                name = {"int": "an integer", "float": "a number"}.get(getattr(item, "__name__", ""), "valid")
                raise argparse.ArgumentTypeError(f"{part!r} in {text!r} is not {name}") from None
        return converted

    parse.__name__ = f"comma list of {getattr(item, '__name__', 'item')}"
    return parse


def comma_completer(choices: Collection[str]) -> Callable[..., list[str]]:
    """A shell completer (argcomplete's ``action.completer``) of a comma list of ``choices``:
    ``can,c`` completes to ``can,camera``, ``can,clock``, … (no choice twice)."""

    def complete(prefix: str, **_options: Any) -> list[str]:
        head, _, last = prefix.rpartition(",")
        given = set(head.split(",")) if head else set()
        start = f"{head}," if head else ""
        return [start + choice for choice in choices if choice.startswith(last) and choice not in given]

    return complete


def current_spellings(argv: list[str], renamed: Mapping[str, str], prog: str, said: TextIO | None = None) -> list[str]:
    """``argv`` with each option of ``renamed`` (old name: current name) given its current name,
    ``--old VALUE`` and ``--old=VALUE`` alike; the first use of each old name is said on
    ``said`` (standard error), in one line."""
    out = sys.stderr if said is None else said
    told: set[str] = set()
    current: list[str] = []
    for arg in argv:
        if arg == "--":
            current.extend(argv[len(current) :])
            break
        name, equals, value = arg.partition("=")
        if name in renamed:
            if name not in told:
                print(f"{prog}: {name} is now {renamed[name]} (the old name still works, for a while)", file=out)
                told.add(name)
            arg = f"{renamed[name]}{equals}{value}"
        current.append(arg)
    return current
