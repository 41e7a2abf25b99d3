"""Keeping clear of robots that stopped: the proximity guard (pure logic, no I/O).

The formation keeps the robots' *references* at least 2 r + clearance apart
(:meth:`robot_agent.geometry.formation.Formation.check`), but a robot that stops (held, faulted,
killed, its cable cut) leaves its reference, and the robot behind it goes on following its own
until the leader's stop reaches it: in the paper's column, 0.7 m apart at 0.4 m/s, that is
enough to touch. So every robot hears the others' states, and each robot that is not running,
or that has been silent for ``silence_s``, is an *obstacle* standing at its last reported pose.

A motion that closes on an obstacle (by more than ``closing_m_s``) within the guard distance

    2 r + clearance / 2 + speed × reaction_s

is refused: the robot holds, and so the leader waits for it. A motion that does not close on
any obstacle (away from it, or along it) is allowed, so a robot is never trapped next to one.
Robots that run are not obstacles: the formation keeps them apart, and their reported poses are
up to one state period old.

Units: m, s, rad; poses (x, y, θ) in the world frame; body velocities (u, v, ω) in the robot's
frame (eq. 6).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass

from numpy.typing import NDArray

from comms.messages import RobotState

RUNNING = "running"


@dataclass(frozen=True)
class ProximitySettings:
    """robot_radius, clearance: the fleet's ``[safety]`` [m]; reaction_s: what the guard adds per
    m/s of the robot's own speed (a cycle, a state's age, the braking) [s]; silence_s: a robot
    not heard for longer is an obstacle [s]; closing_m_s: slower closing is not closing [m/s]."""

    robot_radius: float
    clearance: float
    reaction_s: float = 0.25
    silence_s: float = 0.25
    closing_m_s: float = 0.01

    def guard_m(self, speed: float) -> float:
        """The guard distance at ``speed`` [m/s] [m]."""
        return 2.0 * self.robot_radius + 0.5 * self.clearance + speed * self.reaction_s


class ProximityGuard:
    """Robot ``robot``'s view of the others (see the module docstring). ``offer`` and ``blocks``
    are called from the control loop (the lock lets any thread offer); times are this robot's
    monotonic clock."""

    def __init__(self, robot: int, settings: ProximitySettings) -> None:
        self.robot, self.settings = robot, settings
        self._lock = threading.Lock()
        self._last: dict[int, tuple[tuple[float, float], str, float]] = {}  # robot: (x, y), state, heard

    def offer(self, state: RobotState, heard: float) -> None:
        """Another robot's state, heard at monotonic time ``heard`` [s]."""
        if state.sender == self.robot:
            return
        with self._lock:
            self._last[state.sender] = ((state.pose[0], state.pose[1]), state.safety_state, heard)

    def obstacles(self, now: float) -> dict[int, tuple[float, float]]:
        """The robots that stand: not running, or silent for ``silence_s`` at ``now`` [s]."""
        with self._lock:
            last = dict(self._last)
        return {
            robot: position
            for robot, (position, state, heard) in last.items()
            if state != RUNNING or now - heard > self.settings.silence_s
        }

    def blocks(self, pose: tuple[float, float, float], command: Sequence[float] | NDArray, now: float) -> str | None:
        """Why the body velocity ``command`` (u, v, ω) at ``pose`` may not be applied at ``now``,
        or None: it closes on an obstacle within the guard distance."""
        x, y, theta = pose
        u, v = float(command[0]), float(command[1])
        vx = u * math.cos(theta) - v * math.sin(theta)
        vy = u * math.sin(theta) + v * math.cos(theta)
        guard = self.settings.guard_m(math.hypot(vx, vy))
        for robot, (ox, oy) in sorted(self.obstacles(now).items()):
            dx, dy = ox - x, oy - y
            distance = math.hypot(dx, dy)
            if distance >= guard:
                continue
            closing = (vx * dx + vy * dy) / distance if distance > 0.0 else math.inf
            if closing > self.settings.closing_m_s:
                return f"too close to robot {robot}, which stands ({distance:.2f} m, keeping {guard:.2f} m)"
        return None
