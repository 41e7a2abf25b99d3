"""A held robot moved by an operator: driven by hand, or sent home (pure math, no I/O).

Two motions, each only while a command holds the robot (robot_agent.safety.commands takes the
commands; the supervisor's state ``manual`` says one runs; an emergency stop ends it):

* **drive** (``omni-fleet drive``): the body velocity (u, v [m/s], ω [rad/s], body frame) of the
  operator's newest command, bounded by :class:`ManualLimits`, for ``dead_man_s`` after it
  arrived; no newer command by then, and the robot stands (a dropped link, a released key).
* **home** (``omni-fleet home``): a straight line to the robot's formation start pose at
  ``home_speed`` at most, turning at ``home_yaw_rate`` at most on the way, slowing to a stop
  within the last ``home_speed / home_gain`` metres; it ends when the robot is within
  ``arrive_m`` and ``arrive_rad`` of the pose (:attr:`ManualMotion.arrived`); or, the same way,
  to a waypoint on its way there (``final`` False).

Times are monotonic seconds of this robot; poses are (x, y [m], θ [rad]) in the field frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from robot_agent.geometry.angles import wrap_angle

Velocity = tuple[float, float, float]  # u, v [m/s], ω [rad/s], body frame
Pose = tuple[float, float, float]


@dataclass(frozen=True)
class ManualLimits:
    """How an operator's motions are bounded (see the module docstring)."""

    max_speed: float = 0.3  # drive: |(u, v)| at most [m/s]
    max_yaw_rate: float = 1.0  # drive: |ω| at most [rad/s]
    dead_man_s: float = 0.3  # drive: a command moves the robot this long after its arrival [s]
    home_speed: float = 0.2  # home: the speed along the line [m/s]
    home_yaw_rate: float = 0.5  # home: the turn rate [rad/s]
    home_gain: float = 2.0  # home: speed = min(home_speed, gain · distance) [1/s]
    arrive_m: float = 0.02  # home: this close to the start pose, it has arrived [m]
    arrive_rad: float = 0.03  # home: and this close to its heading [rad]


def bounded_velocity(velocity: Velocity, limits: ManualLimits) -> Velocity:
    """``velocity`` with its speed and yaw rate scaled down to the limits (its direction kept)."""
    u, v, omega = velocity
    speed = math.hypot(u, v)
    if speed > limits.max_speed:
        u, v = u * limits.max_speed / speed, v * limits.max_speed / speed
    return u, v, max(-limits.max_yaw_rate, min(limits.max_yaw_rate, omega))


def toward(pose: Pose, goal: Pose, limits: ManualLimits) -> Velocity | None:
    """The body velocity that drives ``pose`` straight to ``goal`` (None: arrived)."""
    x, y, theta = pose
    dx, dy = goal[0] - x, goal[1] - y
    distance = math.hypot(dx, dy)
    turn = wrap_angle(goal[2] - theta)
    if distance <= limits.arrive_m and abs(turn) <= limits.arrive_rad:
        return None
    speed = min(limits.home_speed, limits.home_gain * distance)
    scale = speed / distance if distance > 0.0 else 0.0
    wx, wy = dx * scale, dy * scale  # world frame
    c, s = math.cos(theta), math.sin(theta)
    omega = max(-limits.home_yaw_rate, min(limits.home_yaw_rate, limits.home_gain * turn))
    return c * wx + s * wy, -s * wx + c * wy, omega


class ManualMotion:
    """The operator's motion of this robot, if one runs (see the module docstring)."""

    def __init__(self, limits: ManualLimits | None = None) -> None:
        self.limits = limits or ManualLimits()
        self.kind: str | None = None  # "drive", "home" or None
        self._velocity: Velocity = (0.0, 0.0, 0.0)
        self._until = -math.inf
        self._goal: Pose | None = None
        self.arrived = False  # the last home ended at its goal (cleared by the next motion)
        self.final = True  # the home under way (or the last) goes to the start pose, not a waypoint

    def drive(self, velocity: Velocity, now: float) -> None:
        """A drive command arrived at ``now``: its velocity, bounded, until ``now + dead_man_s``."""
        self.kind, self.arrived = "drive", False
        self._velocity = bounded_velocity(velocity, self.limits)
        self._until = now + self.limits.dead_man_s

    def home(self, goal: Pose, final: bool = True) -> None:
        """Drive to ``goal``: the start pose (``final``), or a waypoint on the way there."""
        self.kind, self.arrived, self._goal, self.final = "home", False, goal, final

    def cancel(self) -> None:
        self.kind = None

    def command(self, pose: Pose, now: float) -> Velocity | None:
        """This cycle's body velocity, or None when the motion has ended (and :attr:`kind` is
        None from then on): the dead-man ran out, or home arrived."""
        if self.kind == "drive":
            if now <= self._until:
                return self._velocity
        elif self.kind == "home" and self._goal is not None:
            velocity = toward(pose, self._goal, self.limits)
            if velocity is not None:
                return velocity
            self.arrived = True
        self.kind = None
        return None
