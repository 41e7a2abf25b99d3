"""The leader waits for its followers (the paper leaves inter-robot safety to future work).

The leader hears every follower's :class:`~comms.messages.RobotState` (each cycle, on the fleet
network) and decides each cycle how fast its virtual vehicle may go:

* **stop** (ṡ brought to 0) while a follower that has been heard is stale (no state for more than
  ``follower_timeout_s``), faulted, stopped, stopping, stopped by a command, or holding; and
  while a follower that has run falls back to waiting (for plans, for its clock, or starting
  again): it stands where it stopped, and the robots behind it, following the leader's plan,
  would drive through it. Only a follower that has **never run** yet may wait for the leader
  (``waiting_for_leader``: no plan yet, or plans refused; or still starting) without stopping
  it, or the fleet could never start. A follower has run when the leader saw it running or its
  state says it ran in its own incarnation (``RobotState.ran``): a leader that restarted, its
  watch empty, still waits for a follower that ran before and now waits for the new leader
  rather than leave it behind. Resuming needs no exception: the leader keeps publishing its
  plans while it waits (ṡ = 0), and a follower that receives them runs again;
* **slow down** as the largest position error of the running followers grows: ṡ is scaled from
  1 at ``slow_down_error_m[0]`` to 0 at ``slow_down_error_m[1]``, so a lagging follower is waited
  for rather than left behind.

A follower never heard is not waited for (a leader alone runs; a follower that starts late joins
when its plans arrive), except one that ran in the leader's last run (:meth:`FollowerWatch.expect`,
from robot_agent.formation.leader_progress): a leader restarted while that follower was down waits until it
runs again. The speed target changes at most ``brake_m_s2`` per second, so that the
virtual vehicle, and the followers' references from its plans, stop within the wheels' limits.

Pure logic apart from a lock: the agent's loop passes in each state it takes, with the fleet time
it was heard by.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterable
from dataclasses import dataclass

from comms.messages import RobotState
from robot_agent.safety.supervisor import State, SupervisorSettings

# States in which a follower that has never run is no reason to wait (it waits for the leader).
_NO_REASON = {State.RUNNING.value, State.WAITING_FOR_LEADER.value, State.STARTING.value, State.SYNCHRONIZING.value}


@dataclass(frozen=True)
class FleetPace:
    """This cycle's verdict: ``scale`` of u_o for ṡ (0..1), and why not 1 (None: full speed)."""

    scale: float
    reason: str | None


class FollowerWatch:
    """What the leader knows of its followers (see the module docstring)."""

    def __init__(self, followers: Iterable[int], settings: SupervisorSettings) -> None:
        self.followers = tuple(followers)
        self.settings = settings
        self._lock = threading.Lock()
        self._last: dict[int, tuple[RobotState, float]] = {}
        self._have_run: set[int] = set()  # followers once heard running
        self._expected: set[int] = set()  # followers that ran in the leader's last run

    def offer(self, state: RobotState, now: float) -> None:
        """A follower's state, heard by fleet time ``now`` [s]."""
        if state.sender in self.followers:
            with self._lock:
                self._last[state.sender] = (state, now)
                if state.ran or state.safety_state == State.RUNNING.value:
                    self._have_run.add(state.sender)

    def expect(self, robots: Iterable[int]) -> None:
        """``robots`` ran in the leader's last run: each is waited for until heard running."""
        with self._lock:
            self._expected = set(robots) & set(self.followers)
            self._have_run |= self._expected

    def ran(self) -> tuple[int, ...]:
        """The followers that have run, heard or expected (for the next run: leader_progress)."""
        with self._lock:
            return tuple(sorted(self._have_run))

    def pace(self, now: float) -> FleetPace:
        """How fast the virtual vehicle may go at fleet time ``now`` [s]."""
        with self._lock:
            last, have_run, expected = dict(self._last), set(self._have_run), set(self._expected)
        problems = []
        worst_error, worst = 0.0, 0
        for robot in self.followers:
            if robot not in last:
                if robot in expected:
                    problems.append(f"follower {robot} not heard (it ran in the leader's last run)")
                continue
            state, arrived = last[robot]
            silent = now - arrived
            if silent > self.settings.follower_timeout_s:
                problems.append(f"follower {robot} silent (no state for {self.settings.follower_timeout_s:g} s)")
            elif state.safety_state not in _NO_REASON or (
                robot in have_run and state.safety_state != State.RUNNING.value
            ):
                problems.append(f"follower {robot} {state.safety_state}")
            elif state.safety_state == State.RUNNING.value:
                error = math.hypot(state.errors[0], state.errors[1])
                error = error if math.isfinite(error) else math.inf
                if error > worst_error:
                    worst_error, worst = error, robot
        if not self.settings.wait_for_followers:
            problems = []
        if problems:
            return FleetPace(0.0, "waiting for " + ", ".join(problems))
        band = self.settings.slow_down_error_m
        if band is None or worst_error <= band[0]:
            return FleetPace(1.0, None)
        scale = max(0.0, min(1.0, (band[1] - worst_error) / (band[1] - band[0])))
        return FleetPace(scale, f"slowing down for follower {worst}, off its place")


@dataclass
class SpeedRamp:
    """u_o for ṡ, moved toward each cycle's target by at most ``brake_m_s2`` · δ [m/s]."""

    speed: float
    brake_m_s2: float

    def toward(self, target: float, dt: float) -> float:
        step = self.brake_m_s2 * dt
        self.speed = min(max(target, self.speed - step), self.speed + step)
        return self.speed
