"""Shell completion of the command lines (argcomplete), for every omni-* command.

Once per shell (or in ~/.bashrc)::

    eval "$(register-python-argcomplete omni-fleet)"    # and omni-sim, omni-agent, omni-calibrate, omni-doctor

argcomplete is imported only while the shell asks for completions (``_ARGCOMPLETE`` set), so a
normal start pays nothing for it.
"""

from __future__ import annotations

import argparse
import os


def offer_completions(parser: argparse.ArgumentParser) -> None:
    """Answer the shell's completion request and exit, if this run is one; else do nothing."""
    if "_ARGCOMPLETE" in os.environ:
        import argcomplete

        argcomplete.autocomplete(parser)


def parse_command_line(parser: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace | int:
    """The parsed arguments of ``argv`` (None: the process's), or the exit code argparse chose
    after printing help (0) or a usage error (2); a shell's completion request is answered
    first (and exits)."""
    try:
        offer_completions(parser)
        return parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
