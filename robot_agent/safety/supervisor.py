"""The safety supervisor: explicit states, and when the robot may move.

States: starting → synchronizing (the fleet clock) → waiting for leader (followers) → running
→ stopping → stopped, or fault. Every cycle the agent reports what it sees (:class:`Inputs`);
the supervisor answers with the state, whether the wheels may be driven, and why not.

The robot stops (zero speed, then quick stop) on: a stop request (SIGTERM/SIGINT: a clean stop,
final); a commanded stop (an emergency stop or a stop, held until an operator's resume: which
commands count is :mod:`robot_agent.safety.commands`); a stale or refused leader plan (followers: they
wait for the leader); a camera without a new frame for ``camera_timeout_s``; lost localization
confidence; a drive fault or lost drive heartbeat (final: a fault); repeated NMPC failures;
repeated cycle overruns, or one cycle that started more than ``max_cycle_gap_s`` after the one
before (a slow loop holds on elapsed time, not on a count). It resumes by itself when a
transient cause is gone (stale plan, confidence, overruns, the gap), and after a commanded stop
only when it is cleared; while held by a command (not an emergency stop), an operator's motion
(a drive by hand, or home: robot_agent.control.manual) runs in the state ``manual``, on a loop
that keeps its pace, and home only while the robot is localized. Every transition is returned as a
:class:`Transition` for the log and the robot state.

Pure logic: no clocks, no I/O; the agent passes in what it measured.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class SupervisorSettings:
    """The safety thresholds (the robot file's ``[supervisor]`` table).

    Attributes:
        min_confidence: localization confidence below which the robot holds (0..1).
        camera_timeout_s: no new camera frame for longer than this is "not localized" [s].
        max_overrun_streak: this many cycle overruns in a row hold the robot.
        follower_timeout_s: (leader) a follower without a state for longer is stale [s].
        max_cycle_gap_s: the longest time between the starts of two cycles before the robot
            holds [s]: the robot file's ``max_period_s`` twice (a loop slower than that drives on
            setpoints the drives' heartbeat watch still accepts, but that are too old to steer).
        wait_for_followers: (leader) stop the virtual vehicle while a follower is stale, faulted,
            stopped or holding, or waits again after it ran (robot_agent.formation.followers).
        slow_down_error_m: (leader) (start, stop): ṡ is scaled down linearly from 1 at the first
            to 0 at the second of the followers' largest position error [m]; None: never.
        brake_m_s2: (leader) how fast the virtual vehicle's speed target may change [m/s²]
            (0.4 m/s to a stop in 0.8 s and 0.16 m at the default).
        max_tracking_error_m: a robot that sets off (starts, or moves again after any hold)
            further than this from its reference holds instead of driving there [m]: a reference
            that far away (a leader restarted elsewhere, a robot carried off) would send it across
            the field at full speed, past the others. A robot that lags while it drives is not
            held for it (it catches up; the leader slows for a follower that lags). None: never
            (the default; the deployment's robot files set 1 m: on a computer that cannot keep a
            robot up with its leader's pace, such as the emulated test guest, it holds for good).
    """

    min_confidence: float = 0.2
    camera_timeout_s: float = 0.3
    max_overrun_streak: int = 10
    max_cycle_gap_s: float = 0.15
    follower_timeout_s: float = 0.5
    wait_for_followers: bool = True
    slow_down_error_m: tuple[float, float] | None = (0.15, 0.4)
    brake_m_s2: float = 0.5
    max_tracking_error_m: float | None = None


def tracking_problem(error_m: float, settings: SupervisorSettings) -> str | None:
    """Why a command that would close a position error of ``error_m`` [m] may not be applied."""
    if settings.max_tracking_error_m is not None and error_m > settings.max_tracking_error_m:
        return (
            f"{error_m:.2f} m from its reference (at most {settings.max_tracking_error_m:g} m): "
            "it would cross the field to get there; move it there, or restart the fleet"
        )
    return None


class State(enum.Enum):
    STARTING = "starting"
    SYNCHRONIZING = "synchronizing"
    WAITING_FOR_LEADER = "waiting_for_leader"
    RUNNING = "running"
    HOLDING = "holding"  # stopped for a transient cause; resumes by itself
    STOPPED_BY_COMMAND = "stopped_by_command"  # stop or emergency stop: resumes when told
    MANUAL = "manual"  # held by a command, and moved by an operator (robot_agent.control.manual)
    STOPPING = "stopping"  # a clean shutdown is under way
    STOPPED = "stopped"
    FAULT = "fault"


@dataclass(frozen=True)
class Inputs:
    """What the agent saw this cycle."""

    clock_synchronized: bool = True
    leader_plan_fresh: bool = True  # always True for the leader
    localization_confident: bool = True
    drive_fault: str | None = None
    nmpc_unable: bool = False
    # Why the last command was not applied: it closed on a robot that stands (robot_agent.safety.proximity)
    # or it would drive the robot to a reference too far away (tracking_problem).
    command_blocked: str | None = None
    overrun_streak: int = 0
    shutdown_requested: bool = False
    commanded_stop: str | None = None  # why a command holds this robot (robot_agent.safety.commands)
    operator_motion: str | None = None  # a held robot's motion by an operator: "drive", "home" or None
    leader_problem: str | None = None  # why the leader's plans are refused (formation version, ...)
    camera_silent_s: float = 0.0  # how long since the camera's newest frame (inf: none yet) [s]
    cycle_gap_s: float = 0.0  # since the start of the previous cycle [s]


@dataclass(frozen=True)
class Transition:
    """A change of state, with the reason (for the log and the published robot state)."""

    previous: State
    state: State
    reason: str


@dataclass(frozen=True)
class Decision:
    """This cycle's state and what it allows.

    ``may_move``: the wheels may turn. ``solve``: the NMPC is solved this cycle: whenever the
    robot may move, and in a hold that only a solve can end (the NMPC could not control, or its
    command was blocked): it solves, applies nothing and publishes nothing, until it can again.
    """

    state: State
    may_move: bool
    reason: str
    transition: Transition | None
    solve: bool = False


class Supervisor:
    """Decides, every cycle, whether the robot may move (see the module docstring)."""

    def __init__(self, is_follower: bool, settings: SupervisorSettings | None = None) -> None:
        self.is_follower = is_follower
        self.settings = settings or SupervisorSettings()
        self.state = State.STARTING
        self._cause = ""
        self.has_run = False  # this process has been RUNNING (its state says so: RobotState.ran)

    def _go(self, state: State, reason: str, cause: str | None = None) -> Transition | None:
        """A transition when the state changes, or the cause within it (a hold for the camera
        that becomes a hold for overruns); ``cause`` is the reason without the figures that
        change from cycle to cycle (the reason itself when it has none)."""
        cause = cause or reason
        self.has_run = self.has_run or state is State.RUNNING
        if state is self.state and cause == self._cause:
            return None
        transition = Transition(self.state, state, reason)
        self.state, self._cause = state, cause
        return transition

    def update(self, inputs: Inputs) -> Decision:
        if self.state in (State.FAULT, State.STOPPED):
            return Decision(self.state, False, "final state", None)
        if inputs.shutdown_requested:
            return self._decide(State.STOPPING, "shutdown requested")
        if inputs.drive_fault:
            return self._decide(State.FAULT, f"drive fault: {inputs.drive_fault}")
        if inputs.commanded_stop is not None:
            motion = inputs.operator_motion
            problem = self._manual_problem(inputs) if motion is not None else None
            if motion is None or problem == "emergency stop":
                return self._decide(State.STOPPED_BY_COMMAND, inputs.commanded_stop)
            if problem is None:
                return self._decide(State.MANUAL, f"{motion} by an operator", motion)
            # Paused: it goes on by itself when the cause has gone (RobotState.motion says so).
            paused = f"{motion} paused: {problem}"
            return self._decide(State.STOPPED_BY_COMMAND, f"{paused} ({inputs.commanded_stop})", paused)
        if not inputs.clock_synchronized:
            return self._decide(State.SYNCHRONIZING, "fleet clock not synchronized")
        if self.is_follower and not inputs.leader_plan_fresh:
            # Waiting, at the start or after running: the leader tells this state from a hold
            # (robot_agent.formation.followers), and does not wait for a follower that waits for it.
            problem = inputs.leader_problem or "no fresh leader plan"
            # The kind of problem (its text before ":") is the cause: a hostile peer's stamps
            # change from plan to plan, and must not write a line each.
            return self._decide(State.WAITING_FOR_LEADER, problem, problem.split(":")[0])
        if inputs.camera_silent_s > self.settings.camera_timeout_s:
            silent = "none yet" if math.isinf(inputs.camera_silent_s) else f"{inputs.camera_silent_s:.2f} s"
            return self._decide(State.HOLDING, f"not localized: no new camera frame ({silent})", "camera")
        if not inputs.localization_confident:
            return self._decide(State.HOLDING, "localization confidence lost")
        if inputs.nmpc_unable:
            return self._decide(State.HOLDING, "NMPC unable to control", solve=True)
        if inputs.command_blocked is not None:
            blocked = inputs.command_blocked  # its cause: the words before its figures
            cause = "too close" if blocked.startswith("too close") else "tracking error"
            return self._decide(State.HOLDING, blocked, cause, solve=True)
        if inputs.cycle_gap_s > self.settings.max_cycle_gap_s:
            gap, bound = inputs.cycle_gap_s, self.settings.max_cycle_gap_s
            reason = f"slow loop: {gap:.2f} s since the last cycle (at most {bound:g} s)"
            return self._decide(State.HOLDING, reason, "gap")
        if inputs.overrun_streak >= self.settings.max_overrun_streak:
            return self._decide(State.HOLDING, f"{inputs.overrun_streak} cycle overruns in a row", "overruns")
        return self._decide(State.RUNNING, "all checks pass")

    def _manual_problem(self, inputs: Inputs) -> str | None:
        """Why an operator's motion of a held robot may not run (None: it may). A drive needs a
        loop that keeps its pace; home also a robot that knows where it is; an emergency stop
        ends both."""
        if inputs.commanded_stop == "emergency stop":
            return "emergency stop"
        settings = self.settings
        if inputs.cycle_gap_s > settings.max_cycle_gap_s or inputs.overrun_streak >= settings.max_overrun_streak:
            return "slow loop"
        if inputs.operator_motion == "home" and (
            inputs.camera_silent_s > settings.camera_timeout_s or not inputs.localization_confident
        ):
            return "not localized"
        return None

    def _decide(self, state: State, reason: str, cause: str | None = None, solve: bool = False) -> Decision:
        transition = self._go(state, reason, cause)
        running = self.state is State.RUNNING
        return Decision(self.state, running, reason, transition, solve=running or solve)

    def finish(self) -> Transition | None:
        """The clean stop is complete (drives disabled, bus and session closed)."""
        if self.state is State.FAULT:
            return None
        return self._go(State.STOPPED, "clean stop complete")
