"""The simulated robot body: its true pose, moved by what the simulated drives really do.

Every step, the motors' true positions (increments, before any encoder fault) become wheel
angles through the gearing, the turned angles become a body displacement through the inverse
of eq. 7, and the true pose moves along it, integrated exactly (eq. 6). Optional wheel slip
scales each wheel's ground contact by a random factor. This is the world the simulated camera
renders; the agent never reads it (it only sees encoders and frames), so in simulation the
localization is really exercised. With real drives (``omni-agent --hil``) the positions are
the drives' own reports instead.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from drivers.kinematics import OmniKinematics, WheelGearing, integrate_body_velocity


class MotorEncoders(Protocol):
    """What moves the body: the motors' cumulative positions [increments], in wheel order (the
    simulated drives themselves, or a driver's view of real ones: ``EposBank.motor_positions``)."""

    def motor_positions(self) -> Sequence[float]: ...


class BodyKinematics(Protocol):
    """How the body really moves for given wheel turns: eq. 7 inverted (:class:`OmniKinematics`;
    with more than three wheels, the rigid motion nearest to what the wheels did), or a robot
    built otherwise (:class:`TurnedDriveFrame`). ``body_velocity_of`` is the same in floats."""

    def body_velocity(self, wheel_speeds: ArrayLike) -> NDArray: ...

    def body_velocity_of(self, wheel_speeds: Sequence[float]) -> tuple[float, float, float]: ...


@dataclass(frozen=True)
class TurnedDriveFrame:
    """A robot built with its wheels turned by ``angle`` [rad] (counter-clockwise, about the
    centre) from where ``kinematics`` (the robot file's eq. 7) puts them, for instance wheel 1
    mounted at +30° instead of -60°: the wheels' motion, read through eq. 7, is turned by
    ``angle`` in the true body frame (the camera's). ω is unchanged: a turn on the spot looks the
    same from any wheel layout."""

    kinematics: OmniKinematics
    angle: float

    def body_velocity(self, wheel_speeds: ArrayLike) -> NDArray:
        return np.array(self.body_velocity_of(np.asarray(wheel_speeds, dtype=float).tolist()))

    def body_velocity_of(self, wheel_speeds: Sequence[float]) -> tuple[float, float, float]:
        u, v, omega = self.kinematics.body_velocity_of(wheel_speeds)
        c, s = math.cos(self.angle), math.sin(self.angle)
        return c * u - s * v, s * u + c * v, omega


class SimulatedRobot:
    """True pose (x, y, θ) [m, m, rad] of a robot driven by ``drives``."""

    def __init__(
        self,
        drives: MotorEncoders,
        kinematics: BodyKinematics,
        gearing: WheelGearing,
        pose: tuple[float, float, float],
        slip: float = 0.0,
        seed: int = 0,
    ) -> None:
        self.drives, self.kinematics, self.gearing = drives, kinematics, gearing
        self.slip = slip
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()
        self._pose = pose
        self._angles = gearing.wheel_angles_of(drives.motor_positions())

    @property
    def pose(self) -> tuple[float, float, float]:
        with self._lock:
            return self._pose

    def step(self) -> tuple[float, float, float]:
        """Move the true pose by the wheels' motion since the last step; returns the new pose.
        Safe from any thread (each turn is counted once)."""
        with self._lock:
            # In floats: a step runs once a cycle and once a frame, each right after a sleep,
            # where numpy's operations on three numbers cost more than the arithmetic.
            angles = self.gearing.wheel_angles_of(self.drives.motor_positions())
            turned = [now - before for now, before in zip(angles, self._angles, strict=True)]
            self._angles = angles
            if self.slip:
                lost = self._rng.random(len(turned)).tolist()
                turned = [value * (1.0 - self.slip * loss) for value, loss in zip(turned, lost, strict=True)]
            u, v, omega = self.kinematics.body_velocity_of(turned)  # a displacement: dt = 1
            self._pose = integrate_body_velocity(self._pose, u, v, omega, 1.0)
            return self._pose
