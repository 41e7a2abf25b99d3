"""Where the leader's virtual vehicle was: ``<state dir>/leader_s.json``, so that a restarted
leader goes on from the arc length s its last run reached (cumulative: laps count, and the
formation's schedule is a function of it), not from s = 0 with the robot somewhere else; and
which followers had run, so that it waits for each of them even if it never hears one
(robot_agent.formation.followers). To run on without a follower that is gone for good, stop the leader
and remove the file: it then starts a new run from the path's start.

Written at most once a second from the control loop (write, then rename: a crash leaves the old
value or the new one, never half of one; no fsync, which could stall the loop, so a power cut may
lose the last second: s then lies within u_o · 1 s of where the robot stands, and the leader's
projection of its pose takes it from there). Reading never raises: an unreadable file is no
value, said once in the log.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path as FilePath

log = logging.getLogger(__name__)

PERIOD_S = 1.0  # the shortest time between two writes [s]


@dataclass(frozen=True)
class LastRun:
    """What the last run left: its virtual vehicle's s [m] and the followers that had run."""

    s: float
    followers: tuple[int, ...] = ()


class LeaderProgress:
    """``<folder>/leader_s.json`` (see the module docstring); times are monotonic [s]."""

    def __init__(self, folder: FilePath) -> None:
        self.path = folder / "leader_s.json"
        self._written_at = -math.inf
        self._failed = False

    def read(self) -> LastRun | None:
        """The last run's record, or None (no file, or no finite s in it). A list of followers
        that is not a list of robot ids is no follower."""
        try:
            record = json.loads(self.path.read_text())
            s = record["s"]
        except FileNotFoundError:
            return None
        except (OSError, ValueError, KeyError, TypeError) as exc:
            log.warning("leader progress file %s unreadable (%s): starting from the path's start", self.path, exc)
            return None
        if isinstance(s, bool) or not isinstance(s, int | float) or not math.isfinite(s):
            log.warning("leader progress file %s holds no arc length: starting from the path's start", self.path)
            return None
        robots = record.get("followers", [])
        if not isinstance(robots, list) or not all(type(r) is int and r >= 0 for r in robots):
            robots = []
        return LastRun(float(s), tuple(sorted(set(robots))))

    def due(self, now: float | None = None) -> bool:
        """A write is due: the last one is at least ``PERIOD_S`` old at monotonic ``now``."""
        return (time.monotonic() if now is None else now) - self._written_at >= PERIOD_S

    def record(self, s: float, now: float | None = None, followers: Iterable[int] = (), force: bool = False) -> None:
        """Keep ``s`` [m] and the ``followers`` that have run for the next start, if a write is
        :meth:`due` (or ``force``: a new run from the start, written now); never raises."""
        now = time.monotonic() if now is None else now
        if not (force or self.due(now)) or not math.isfinite(s):
            return
        self._written_at = now
        temporary = self.path.with_suffix(".tmp")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            temporary.write_text(json.dumps({"s": s, "followers": sorted(followers)}))
            temporary.replace(self.path)
        except OSError as exc:
            if not self._failed:
                log.error("leader progress file %s: %s; a restart starts from the path's start", self.path, exc)
            self._failed = True
