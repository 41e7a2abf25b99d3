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
