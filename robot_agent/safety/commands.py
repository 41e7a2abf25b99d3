"""Operator commands → whether a commanded stop holds this robot (pure logic, no I/O).

The rules (an emergency stop is never lost):

* An **emergency stop** is taken from any member of the fleet, whatever its age, order or stamp,
  and latches.
* A **stop** and a **resume** are taken only from the fleet's operator ids, and only when their
  stamp (the sender's fleet time) is at most ``max_age`` old and at most ``max_future`` ahead of
  this robot's fleet clock.
* Every stop or emergency stop taken gets the next **latch number** (1, 2, ... per incarnation),
  which the robot's state shows. A resume clears the robot's stop only if it *acknowledges* it:
  it names this robot, this incarnation and its newest latch number, as the operator's station
  saw them. A stop that arrived after the operator looked (even 10 ms before the resume, with
  clocks 25 ms apart) has a number the resume does not name: the robot stays stopped. Nothing
  here compares fleet-clock stamps, so a fleet clock that starts again from a rebooted leader's
  boot does not keep a stop latched either.
* Commands of one cycle are applied in their order of arrival: a resume and a later stop leave
  the robot stopped, a stop and a resume of the same cycle too (the resume names the older
  number).
* ``start_stopped`` (or ``held``, a stop carried over a restart): the robot begins held, as
  latch 1 of its new incarnation, so only a resume that saw this incarnation moves it.
* A **hold of the robot's own** (:meth:`CommandLatch.hold_for`: a flat battery) latches as a
  stop does, and is cleared the same way: by a resume that acknowledges it.
* A **place** (an operator telling the robot the pose it stands at) is taken, under the rules of
  a stop, only while a command holds the robot: a robot that drives is not re-localized under
  its own wheels. It neither latches nor clears a stop.
* A **drive** or a **home** (an operator moving a held robot: robot_agent.control.manual) is taken
  under the same rules, only while a command other than an emergency stop holds the robot, and a
  drive only when it is at most ``max_drive_age`` old (a drive that waited in a queue is not
  driven on). Neither latches nor clears a stop; any stop or resume taken ends the motion.

Each refusal is counted by reason in ``refused``.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Collection, Iterable
from dataclasses import dataclass

from comms.messages import Command

log = logging.getLogger(__name__)

EMERGENCY_STOP = "emergency_stop"
STOP = "stop"
RESUME = "resume"
PLACE = "place"
DRIVE = "drive"
HOME = "home"


@dataclass(frozen=True)
class CommandPolicy:
    """Who may command and how old a command may be (the fleet file's ``[network]``)."""

    operators: frozenset[int]
    max_age: float = 5.0
    max_future: float = 0.2
    max_drive_age: float = 0.3  # the dead-man of robot_agent.control.manual [s]

    @staticmethod
    def of(operators: Collection[int], max_age: float = 5.0, max_future: float = 0.2) -> CommandPolicy:
        return CommandPolicy(frozenset(operators), max_age, max_future)


class CommandLatch:
    """The commanded stop of robot ``robot`` in its incarnation ``incarnation`` (see the module
    docstring)."""

    def __init__(
        self,
        policy: CommandPolicy,
        robot: int,
        incarnation: int,
        start_stopped: bool = False,
        held: str | None = None,
    ) -> None:
        """``held``: begin held for this reason (a stop carried over a restart, robot_agent.safety.hold_file);
        ``start_stopped``: the same, for the reason "waiting for the start command"."""
        self.policy, self.robot, self.incarnation = policy, robot, incarnation
        self.reason: str | None = held or ("waiting for the start command" if start_stopped else None)
        self.latch = 1 if self.reason else 0  # the newest stop's number (0: none yet)
        self.refused: Counter[str] = Counter()
        self.resumed = False  # the last cycle took a resume that acknowledged this robot's state
        self.placed: tuple[float, float, float] | None = None  # the last cycle's place, if it took one
        self.moved: Command | None = None  # the last cycle's newest drive or home taken
        self.changed = False  # the last cycle took a stop or a resume, or latched one (a motion under way ends)

    @property
    def holding(self) -> bool:
        return self.reason is not None

    def cycle(self, received: Iterable[tuple[Command, float]]) -> str | None:
        """Apply this cycle's commands, in order, each with this robot's fleet time when it
        arrived; returns the reason the robot is held (None: not held by a command)."""
        self.resumed, self.placed, self.moved = False, None, None
        latch, reason = self.latch, self.reason
        for command, arrived in received:
            if command.action == EMERGENCY_STOP:
                self._latch("emergency stop", command)
            elif not self._acceptable(command, arrived):
                continue
            elif command.action == STOP:
                self._latch("stop command" if self.reason != "emergency stop" else self.reason, command)
            elif command.action == RESUME:
                self._resume(command)
            elif command.action == PLACE and command.pose is not None:
                if self.reason is None:
                    self._refuse("not held: only a held robot is placed", command, "place while not held")
                else:
                    self.placed = command.pose
            elif command.action in (DRIVE, HOME):
                self._take_motion(command, arrived)
        self.changed = self.latch != latch or self.reason != reason or self.resumed
        if self.changed:
            self.moved = None
        return self.reason

    def _take_motion(self, command: Command, arrived: float) -> None:
        if self.reason is None:
            why = "not held: only a held robot is moved by an operator"
            self._refuse(why, command, f"{command.action} while not held")
        elif self.reason == "emergency stop":
            self._refuse("an emergency stop holds it", command, f"{command.action} under an emergency stop")
        elif command.action == DRIVE and arrived - command.stamp > self.policy.max_drive_age:
            self._refuse(f"older than {self.policy.max_drive_age:g} s", command, "drive too old")
        else:
            self.moved = command

    def hold_for(self, reason: str) -> None:
        """A stop the robot latches itself (``reason``, for the state and the log), after this
        cycle's commands: like a stop taken among them, it ends a motion (:attr:`changed`, no
        :attr:`moved`). An emergency stop in force stays the reason shown."""
        log.warning("%s (stop %d)", reason, self.latch + 1)
        if self.reason != "emergency stop":
            self.reason = reason
        self.latch += 1
        self.changed, self.moved = True, None

    def _latch(self, reason: str, command: Command) -> None:
        if self.reason != reason:
            log.warning("%s from %d (stop %d)", reason, command.sender, self.latch + 1)
        self.reason = reason
        self.latch += 1

    def _resume(self, command: Command) -> None:
        mine = [ack for ack in command.acknowledges if ack.robot == self.robot]
        if not any(ack.incarnation == self.incarnation and ack.latch == self.latch for ack in mine):
            seen = ", ".join(f"stop {ack.latch} of incarnation {ack.incarnation}" for ack in mine) or "nothing"
            self._refuse(f"resume acknowledges {seen}, not this robot's newest stop", command, "unacknowledged")
            return
        self.resumed = True
        if self.reason is not None:
            log.warning("resume from %d clears stop %d: %s", command.sender, self.latch, self.reason)
            self.reason = None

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

    def _refuse(self, why: str, command: Command, reason: str | None = None) -> None:
        """Count a refusal under ``reason`` (``why`` by default); log the first of each reason."""
        reason = reason or why
        if self.refused[reason] == 0:
            log.warning("command %s from %d refused: %s", command.action, command.sender, why)
        self.refused[reason] += 1
