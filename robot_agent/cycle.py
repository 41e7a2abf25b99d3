"""The records one control cycle passes between its steps: sense → decide → act → report.

:class:`Sensed` is what the sense step knows before anything is decided (the drives' feedback,
the pose estimate, the time, the operators' commands); the supervisor's
:class:`~robot_agent.safety.supervisor.Decision` is the decide step's; :class:`Action` is what
the act step sent to the wheels and why; :class:`Carried` is what one cycle leaves to the next
(the supervisor's inputs that only a cycle's end knows: overruns, a blocked or unable command).
Times are ``time.monotonic()`` seconds unless named fleet time.
"""

from __future__ import annotations

from dataclasses import dataclass

from numpy.typing import NDArray

from comms.messages import Command
from drivers.wheel_drives import WheelFeedback
from localization.mcl import PoseEstimate
from robot_agent.control.mpc import Solution

Pose = tuple[float, float, float]  # x [m], y [m], θ [rad], field frame


@dataclass(frozen=True)
class Sensed:
    """The sense step's record of one cycle.

    Attributes:
        start: the cycle's start [s].
        gap_s: since the previous cycle's start [s] (0 for the first).
        period: this cycle's sampling period δ_k [s] (:mod:`robot_agent.runtime.timing`).
        now: fleet time when the cycle sensed [s] (:class:`comms.clock.FleetClock`).
        feedback: the drives' latest report.
        estimate: the localizer's pose estimate after this cycle's odometry.
        camera_silent_s: since the newest frame's capture [s] (inf before the first).
        true_pose: the simulation's true pose at ``now``, for the run log (None on a robot).
        received: the commands for this robot since the last cycle, with their fleet arrival time.
        phases: the sense step's parts, and the previous cycle's telemetry, [s].
        wheel_slip: what of the wheels' turns since the last cycle no rigid motion explains [m]
            (:attr:`drivers.odometry.OdometryStep.slip`: 0 on three wheels).
    """

    start: float
    gap_s: float
    period: float
    now: float
    feedback: WheelFeedback
    estimate: PoseEstimate
    camera_silent_s: float
    true_pose: Pose | None
    received: list[tuple[Command, float]]
    phases: dict[str, float]
    wheel_slip: float = 0.0

    @property
    def pose(self) -> Pose:
        return self.estimate.pose

    @property
    def operator_command(self) -> str | None:
        """The actions received this cycle, comma-separated, for the run log (None: none)."""
        return ",".join(command.action for command, _ in self.received) or None


@dataclass(frozen=True)
class Action:
    """The act step's record: what was sent to the wheels, and what the NMPC said.

    Attributes:
        wheels: the wheel-speed setpoints sent [rad/s], wheel order (zeros unless applied).
        solution: the NMPC's solution this cycle (None when it did not solve).
        applied: the solution's command was sent to the wheels (and its plan may be published).
        blocked: why a solution's command was not applied (supervisor.Inputs.command_blocked).
        unable: the NMPC could not control (supervisor.Inputs.nmpc_unable).
        phases: the act step's parts [s] (``nmpc`` when it solved, ``can``).
        manual: the operator's body velocity sent instead (u, v [m/s], ω [rad/s]), if one was.
    """

    wheels: NDArray
    solution: Solution | None
    applied: bool
    blocked: str | None
    unable: bool
    phases: dict[str, float]
    manual: tuple[float, float, float] | None = None


@dataclass
class Carried:
    """What one cycle leaves to the next.

    Attributes:
        start: the last cycle's start [s] (None before the first).
        may_move: the last decision let the robot move.
        drove: the last cycle applied a command (a robot at rest "sets off" when it next does).
        unable, blocked: the last action's (the supervisor's inputs for this cycle).
        overruns: consecutive cycles longer than their period.
        telemetry_s: the last cycle's telemetry time, measured after its run-log row [s].
        last_frame: the newest frame's capture stamp so far [s] (0: none yet).
        ready: systemd has been told READY.
    """

    start: float | None = None
    may_move: bool = False
    drove: bool = False
    unable: bool = False
    blocked: str | None = None
    overruns: int = 0
    telemetry_s: float = 0.0
    last_frame: float = 0.0
    ready: bool = False
