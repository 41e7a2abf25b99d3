"""What every omni-* command does with the ends a user causes that are not its own errors:
a closed pipe (``omni-fleet status | head``), Ctrl-C, and no answer on standard input (no
terminal). Each is one line on standard error and an exit code, never a traceback.

=====================  ===============================================================  ======
cause                  what is printed                                                  exit
=====================  ===============================================================  ======
closed standard output nothing (the reader has what it wanted)                         141
Ctrl-C (SIGINT)        ``PROG: interrupted``                                            130
end of standard input  ``PROG: standard input ended before an answer (no terminal?)``   1
=====================  ===============================================================  ======

The exit codes are the shell's for a process ended by SIGPIPE (128 + 13) and SIGINT (128 + 2).
A command's own errors (a bad file, a missing device) it reports itself, in one line.
"""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable

BROKEN_PIPE_EXIT = 128 + 13
INTERRUPTED_EXIT = 128 + 2


def guarded(prog: str) -> Callable[[Callable[..., int]], Callable[..., int]]:
    """Wrap a command's ``main`` (see the module docstring)."""

    def wrap(main: Callable[..., int]) -> Callable[..., int]:
        @functools.wraps(main)
        def run(*args, **kwargs) -> int:
            try:
                return main(*args, **kwargs)
            except BrokenPipeError:
                # Python would complain again when it flushes stdout at exit: point it at nothing.
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, sys.stdout.fileno())
                return BROKEN_PIPE_EXIT
            except KeyboardInterrupt:
                print(f"\n{prog}: interrupted", file=sys.stderr)
                return INTERRUPTED_EXIT
            except EOFError:
                print(f"{prog}: standard input ended before an answer (no terminal?)", file=sys.stderr)
                return 1

        return run

    return wrap
