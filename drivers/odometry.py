"""Wheel odometry: encoder angles → body displacement (inverse of eq. 7, then eq. 6).

Between two readings each wheel turned by Δφ_i [rad]; with constant body velocity over the
interval, the body-frame displacement is (Δx_b, Δy_b, Δθ) = W⁻¹ Δφ (eq. 7 inverted, W the wheel
matrix; a least-squares inverse for more than three wheels, whose residual says how much the
wheels disagreed: slip), and the world pose moves along the corresponding arc, integrated exactly
(:func:`drivers.kinematics.integrate_body_velocity`). The motion model of the localization uses
the body displacement; a dead-reckoned pose is kept too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from drivers.kinematics import OmniKinematics, integrate_body_velocity


@dataclass(frozen=True)
class OdometryStep:
    """The motion between two readings.

    Attributes:
        displacement: (Δx, Δy, Δθ) in the body frame at the start of the interval [m, m, rad],
            for a constant body velocity over it.
        pose: the dead-reckoned world pose after the step (x, y, θ) [m, m, rad].
        slip: the root mean square over the wheels of the rim distance [m] that no rigid motion
            explains (:meth:`drivers.kinematics.OmniKinematics.fit`): 0 on three wheels.
    """

    displacement: tuple[float, float, float]
    pose: tuple[float, float, float]
    slip: float = 0.0


class WheelOdometry:
    """Integrates wheel angles into body displacements and a dead-reckoned pose.

    The step is plain Python on the wheels' floats (numpy only for the slip of more than three
    wheels): it runs once a cycle right after the loop wakes, where each numpy call on three
    numbers cost tens of µs in a slow phase of this machine (docs/performance.md)."""

    def __init__(self, kinematics: OmniKinematics, pose: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.kinematics = kinematics
        self.pose = pose
        self._angles: list[float] | None = None

    def reset(self, pose: tuple[float, float, float], angles: ArrayLike | None = None) -> None:
        """Set the dead-reckoned pose (and optionally the current wheel angles [rad])."""
        self.pose = pose
        self._angles = None if angles is None else self._floats(angles)

    def _floats(self, angles: ArrayLike) -> list[float]:
        flat = angles.ravel() if isinstance(angles, np.ndarray) else np.ravel(angles)
        values = flat.tolist()
        if len(values) != self.kinematics.count:
            raise ValueError(f"expected {self.kinematics.count} wheel angles, got {len(values)}")
        return [float(value) for value in values]

    def update(self, angles: ArrayLike) -> OdometryStep:
        """Wheel angles now [rad] → the motion since the previous call (zero on the first)."""
        values = self._floats(angles)
        finite = all(math.isfinite(value) for value in values)
        if self._angles is None or not finite:
            if finite:
                self._angles = values
            return OdometryStep((0.0, 0.0, 0.0), self.pose)
        turned = [now - before for now, before in zip(values, self._angles, strict=True)]
        self._angles = values
        # Eq. 7 inverted for a displacement: the same linear map as for velocities (dt = 1).
        u, v, omega = self.kinematics.body_velocity_of(turned)
        slip = self.kinematics.fit(np.array(turned)).residual if self.kinematics.count > 3 else 0.0
        displacement = integrate_body_velocity((0.0, 0.0, 0.0), u, v, omega, 1.0)
        self.pose = integrate_body_velocity(self.pose, u, v, omega, 1.0)
        return OdometryStep(displacement, self.pose, slip)
