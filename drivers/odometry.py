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
from numpy.typing import ArrayLike, NDArray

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

    displacement: NDArray
    pose: tuple[float, float, float]
    slip: float = 0.0


class WheelOdometry:
    """Integrates wheel angles into body displacements and a dead-reckoned pose."""

    def __init__(self, kinematics: OmniKinematics, pose: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.kinematics = kinematics
        self.pose = pose
        self._angles: NDArray | None = None

    def reset(self, pose: tuple[float, float, float], angles: ArrayLike | None = None) -> None:
        """Set the dead-reckoned pose (and optionally the current wheel angles [rad])."""
        self.pose = pose
        self._angles = None if angles is None else np.asarray(angles, dtype=float).copy()

    def update(self, angles: ArrayLike) -> OdometryStep:
        """Wheel angles now [rad] → the motion since the previous call (zero on the first)."""
        angles = np.asarray(angles, dtype=float).reshape(self.kinematics.count)
        finite = all(math.isfinite(value) for value in angles.tolist())
        if self._angles is None or not finite:
            if finite:
                self._angles = angles.copy()
            return OdometryStep(np.zeros(3), self.pose)
        turned = angles - self._angles
        self._angles = angles.copy()
        # Eq. 7 inverted for a displacement: the same linear map as for velocities (dt = 1).
        fit = self.kinematics.fit(turned)
        u, v, omega = fit.body
        displacement = np.array(integrate_body_velocity((0.0, 0.0, 0.0), u, v, omega, 1.0))
        self.pose = integrate_body_velocity(self.pose, u, v, omega, 1.0)
        return OdometryStep(displacement, self.pose, fit.residual)
