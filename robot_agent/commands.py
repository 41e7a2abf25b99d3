"""Operator commands → whether a commanded stop holds this robot (pure logic, no I/O).

The rules (an emergency stop is never lost):

* An **emergency stop** is taken from any member of the fleet, whatever its age, order or stamp,
  and latches.
* A **stop** and a **resume** are taken only from the fleet's operator ids, and only when their
  stamp (the sender's fleet time) is at most ``max_age`` old and at most ``max_future`` ahead of
  this robot's fleet clock.
* A latched stop is recorded with this robot's fleet time *when it arrived*. A resume clears it
  only if it was stamped after that: a resume sent before an emergency stop but delivered after
  it (or replayed) cannot undo it.
* Within one control cycle a stop or an emergency stop beats any resume of the same cycle.
* ``start_stopped`` (or ``held``, a stop carried over a restart): the robot begins held, as if a
  stop had arrived at its first cycle, so only a resume sent after it started moves it.

Each refusal is counted by reason in ``refused``.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Collection, Iterable
from dataclasses import dataclass

from comms.messages import Command

log = logging.getLogger(__name__)

EMERGENCY_STOP = "emergency_stop"
STOP = "stop"
RESUME = "resume"


@dataclass(frozen=True)
class CommandPolicy:
    """Who may command and how old a command may be (the fleet file's ``[network]``)."""

    operators: frozenset[int]
    max_age: float = 5.0
    max_future: float = 0.2

    @staticmethod
    def of(operators: Collection[int], max_age: float = 5.0, max_future: float = 0.2) -> CommandPolicy:
        return CommandPolicy(frozenset(operators), max_age, max_future)


class CommandLatch:
    """The commanded stop of one robot (see the module docstring)."""

    def __init__(self, policy: CommandPolicy, start_stopped: bool = False, held: str | None = None) -> None:
        """``held``: begin held for this reason (a stop carried over a restart, robot_agent.hold_file);
        ``start_stopped``: the same, for the reason "waiting for the start command"."""
        self.policy = policy
        self.reason: str | None = held or ("waiting for the start command" if start_stopped else None)
        self.latched_at = math.nan if self.reason else -math.inf  # nan: at the first cycle
        self.refused: Counter[str] = Counter()
        self.resumed = False  # the last cycle took an operator's resume (whether or not it cleared a stop)

    @property
    def holding(self) -> bool:
        return self.reason is not None

    def cycle(self, received: Iterable[tuple[Command, float]], now: float) -> str | None:
        """Apply this cycle's commands, each with this robot's fleet time when it arrived;
        returns the reason the robot is held (None: not held by a command)."""
        if math.isnan(self.latched_at):
            self.latched_at = now
        stopped_now = False
        resumes: list[Command] = []
        for command, arrived in received:
            if command.action == EMERGENCY_STOP:
                self._latch("emergency stop", arrived, command)
                stopped_now = True
            elif self._acceptable(command, arrived):
                if command.action == STOP:
                    if self.reason != "emergency stop":
                        self._latch("stop command", arrived, command)
                    else:
                        self.latched_at = max(self.latched_at, arrived)
                    stopped_now = True
                elif command.action == RESUME:
                    resumes.append(command)
        self.resumed = False
        for resume in resumes:
            if stopped_now:
                self._refuse("resume in the same cycle as a stop", resume)
            elif self.reason is not None and resume.stamp <= self.latched_at:
                self._refuse("resume older than the stop it would clear", resume)
            else:
                self.resumed = True
                if self.reason is not None:
                    log.warning("resume from %d clears: %s", resume.sender, self.reason)
                    self.reason = None
        return self.reason

    def _latch(self, reason: str, arrived: float, command: Command) -> None:
        if self.reason != reason:
            log.warning("%s from %d", reason, command.sender)
        self.reason = reason
        self.latched_at = arrived if self.latched_at == -math.inf else max(self.latched_at, arrived)

    def _acceptable(self, command: Command, arrived: float) -> bool:
        policy = self.policy
        if command.sender not in policy.operators:
            self._refuse("not from an operator", command)
            return False
        age = arrived - command.stamp
        if age > policy.max_age:
            self._refuse("too old", command)
            return False
        if age < -policy.max_future:
            self._refuse("from the future", command)
            return False
        return True

    def _refuse(self, reason: str, command: Command) -> None:
        if self.refused[reason] == 0:
            log.warning("command %s from %d refused: %s", command.action, command.sender, reason)
        self.refused[reason] += 1
