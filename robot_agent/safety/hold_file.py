"""Stops that survive a restart: ``<state dir>/hold.json`` says why the *next* start must come
up held, were this process to end now.

While the agent runs, the file always holds a reason: the commanded stop in force (an emergency
stop, a stop, a hold carried over from the last run), or else "the agent did not stop cleanly".
So a crash, a SIGKILL or a watchdog kill leaves the second, a fault exit writes the fault, and
only a clean exit with no stop in force removes the file. The next start reads it and begins held
(robot_agent.safety.commands: as if a stop had come at its first cycle) until an operator's resume sent
after that start.

The file is replaced atomically (write, fsync, rename), so a power cut leaves the old reason or the
new one, never half of one; an unreadable file counts as a reason to hold. Writing never raises:
a failure is logged once (the robot then runs without this protection, and says so).
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path as FilePath

log = logging.getLogger(__name__)

UNCLEAN_EXIT = "the agent did not stop cleanly (crash, kill or watchdog)"
_CARRIED = "held over a restart: "


def carried_over(reason: str | None) -> str | None:
    """The commanded stop a start begins with, from the reason the last run left (None: none);
    prefixed once, however many restarts it went through."""
    if reason is None:
        return None
    return reason if reason.startswith(_CARRIED) else _CARRIED + reason


class HoldFile:
    """``<folder>/hold.json`` (see the module docstring)."""

    def __init__(self, folder: FilePath) -> None:
        self.path = folder / "hold.json"
        self._written: str | None = None
        self._failed = False

    def read(self) -> str | None:
        """The reason the last run left, or None when it ended cleanly with no stop in force."""
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return None
        except OSError as exc:
            return f"hold file unreadable ({exc})"
        try:
            reason = json.loads(text)["reason"]
        except (ValueError, KeyError, TypeError):
            return f"hold file unreadable ({self.path})"
        return reason if isinstance(reason, str) and reason else f"hold file unreadable ({self.path})"

    def write(self, reason: str) -> None:
        """Make ``reason`` what the next start finds (only touches the disk when it changes)."""
        if reason == self._written:
            return
        temporary = self.path.with_suffix(".tmp")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(temporary, "w") as file:
                json.dump({"reason": reason}, file)
                file.flush()
                os.fsync(file.fileno())
            temporary.replace(self.path)
            self._written = reason
        except OSError as exc:
            self._fail(exc)

    def clear(self) -> None:
        """A clean exit with no stop in force: the next start runs."""
        try:
            self.path.unlink(missing_ok=True)
            self._written = None
        except OSError as exc:
            self._fail(exc)

    def _fail(self, exc: OSError) -> None:
        if not self._failed:
            log.error("hold file %s: %s; a stop will not survive a restart", self.path, exc)
        self._failed = True
