"""Kinematics of a three-wheeled omnidirectional robot (paper, section III).

Frames and units
----------------
* World frame: pose (x, y, θ) in m, m, rad; θ is the angle of the body axis X_m (eq. 6).
* Body frame: velocity (u, v, ω) in m/s, m/s, rad/s, with u along X_m, v along Y_m.
* Wheels: rim speeds q̇ in m/s (eq. 7: wheel radius × wheel angular speed) and wheel angular
  speeds in rad/s. Motor rpm and encoder counts are the job of :class:`WheelGearing`.

Eq. 7 maps body velocity to rim speeds::

    [q̇1]   [ cos δ   sin δ   L_w ] [u]
    [q̇2] = [-cos δ   sin δ   L_w ] [v]
    [q̇3]   [   0      -1     L_w ] [ω]

with δ the wheel orientation in the body frame and L_w the distance of each wheel from the
robot's centre. Its determinant is 2 L_w cos δ (1 + sin δ), so the matrix is invertible for
L_w > 0, cos δ ≠ 0 and sin δ ≠ -1.

Where the wheels are
--------------------
Row i of eq. 7 is q̇_i = n_i · (u, v) + L_w ω: wheel i rolls along the unit vector n_i (its
rolling direction: the way a positive wheel speed drives the robot at that wheel), and its ω term is
+L_w, so n_i is the tangent of a counter-clockwise turn at the wheel's mounting position, which
therefore lies 90° clockwise of n_i. For δ = 30° (:meth:`OmniKinematics.wheel_mounts`):

=====  =========================  ======================================
wheel  mounted at (body frame)    rolls towards, for a positive speed
=====  =========================  ======================================
1      -60° (front right)         +30° = δ (forward, a little left)
2      +60° (front left)          +150° = 180° - δ (back, a little left)
3      180° (rear)                -90° (to the right)
=====  =========================  ======================================

The body x axis X_m is the robot's front and the camera's 0°; y is to its left. A robot built
with wheel 1 *at* +30° has its drive frame turned by 90° and drives sideways when told to go
forward: ``docs/wheel-geometry.md`` has the drawing, and ``omni-calibrate wheels --ground``
measures the turn with the camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

# Smallest |det| of eq. 7's matrix divided by L_w we accept: below it the wheels cannot
# produce every body motion with bounded speeds.
_MIN_NORMALISED_DETERMINANT = 1e-3


def body_to_world(theta: ArrayLike, u: ArrayLike, v: ArrayLike) -> tuple[NDArray, NDArray]:
    """Eq. 6: body-frame velocity (u, v) [m/s] at heading θ [rad] → world velocity (ẋ, ẏ) [m/s]."""
    c, s = np.cos(theta), np.sin(theta)
    return c * np.asarray(u) - s * np.asarray(v), s * np.asarray(u) + c * np.asarray(v)


def world_to_body(theta: ArrayLike, xdot: ArrayLike, ydot: ArrayLike) -> tuple[NDArray, NDArray]:
    """Inverse of eq. 6: world velocity (ẋ, ẏ) [m/s] at heading θ [rad] → body (u, v) [m/s]."""
    c, s = np.cos(theta), np.sin(theta)
    return c * np.asarray(xdot) + s * np.asarray(ydot), -s * np.asarray(xdot) + c * np.asarray(ydot)


def integrate_body_velocity(
    pose: tuple[float, float, float], u: float, v: float, omega: float, dt: float
) -> tuple[float, float, float]:
    """Integrate eq. 6 exactly over ``dt`` [s] for a body velocity held constant.

    ``pose`` is (x [m], y [m], θ [rad]) in the world frame; the result is the pose after ``dt``.
    The body moves on a circular arc (a straight line when ω = 0): this is the SE(2)
    exponential, so odometry and the simulated plant do not drift with the step size.
    """
    x, y, theta = pose
    dtheta = omega * dt
    if abs(dtheta) < 1e-9:
        # Series of sin(a)/a and (1 - cos a)/a to second order.
        a = 1.0 - dtheta * dtheta / 6.0
        b = dtheta / 2.0
    else:
        a = math.sin(dtheta) / dtheta
        b = (1.0 - math.cos(dtheta)) / dtheta
    # Displacement in the body frame at the start of the interval.
    dx_body = (a * u - b * v) * dt
    dy_body = (b * u + a * v) * dt
    c, s = math.cos(theta), math.sin(theta)
    return (x + c * dx_body - s * dy_body, y + s * dx_body + c * dy_body, theta + dtheta)


@dataclass(frozen=True)
class WheelMount:
    """Where one wheel sits and which way it rolls, in the body frame (see the module docstring).

    Attributes:
        wheel: 1, 2 or 3 (the row of eq. 7).
        position_deg: direction of the wheel's contact point from the robot centre [deg, (-180, 180]].
        rolling_deg: direction a positive wheel speed drives the robot at that wheel [deg, (-180, 180]].
    """

    wheel: int
    position_deg: float
    rolling_deg: float


def _read_only(array: NDArray) -> NDArray:
    array.setflags(write=False)
    return array


def _degrees(angle: float) -> float:
    """``angle`` [rad] as degrees in (-180, 180], rounded to 1e-9 so 180 stays 180."""
    degrees = round(math.degrees(math.atan2(math.sin(angle), math.cos(angle))), 9)
    return 180.0 if degrees == -180.0 else degrees + 0.0


@dataclass(frozen=True)
class OmniKinematics:
    """Eq. 7 and its inverse for one robot.

    Attributes:
        delta: wheel orientation δ in the body frame [rad] (π/6 for wheels 120° apart).
        wheel_distance: L_w, distance from the robot centre to each wheel [m].
        wheel_radius: radius of the omni wheels [m].
    """

    delta: float
    wheel_distance: float
    wheel_radius: float

    def __post_init__(self) -> None:
        for name in ("delta", "wheel_distance", "wheel_radius"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
        if self.wheel_distance <= 0.0:
            raise ValueError(f"wheel_distance must be > 0 m, got {self.wheel_distance}")
        if self.wheel_radius <= 0.0:
            raise ValueError(f"wheel_radius must be > 0 m, got {self.wheel_radius}")
        normalised = 2.0 * math.cos(self.delta) * (1.0 + math.sin(self.delta))
        if abs(normalised) < _MIN_NORMALISED_DETERMINANT:
            raise ValueError(
                f"delta = {self.delta} rad makes eq. 7 singular (cos δ (1 + sin δ) ≈ 0): "
                "the wheels cannot produce every body motion"
            )

    @cached_property
    def rim_matrix(self) -> NDArray:
        """Eq. 7's matrix: rim speeds [m/s] = matrix @ (u, v, ω) (read-only, built once)."""
        c, s, lw = math.cos(self.delta), math.sin(self.delta), self.wheel_distance
        return _read_only(np.array([[c, s, lw], [-c, s, lw], [0.0, -1.0, lw]]))

    def wheel_mounts(self) -> tuple[WheelMount, WheelMount, WheelMount]:
        """Each wheel's mounting direction and rolling direction, read off eq. 7's rows: the
        rolling direction is the row's (u, v) part, the mount 90° clockwise of it (the ω term is
        +L_w for every wheel, so a positive speed turns the robot counter-clockwise)."""
        mounts = []
        for wheel, (cu, cv, _) in enumerate(self.rim_matrix, start=1):
            rolling = math.atan2(cv, cu)
            mounts.append(WheelMount(wheel, _degrees(rolling - math.pi / 2), _degrees(rolling)))
        return (mounts[0], mounts[1], mounts[2])

    @cached_property
    def wheel_matrix(self) -> NDArray:
        """Body velocity (u, v, ω) → wheel angular speeds [rad/s]: eq. 7 divided by the radius."""
        return _read_only(self.rim_matrix / self.wheel_radius)

    @cached_property
    def wheel_rows(self) -> tuple[tuple[float, float, float], ...]:
        """:attr:`wheel_matrix` as plain numbers, one (u, v, ω) row per wheel: what the NMPC's
        wheel constraints are built from (the controller does not import the drivers)."""
        return tuple((float(a), float(b), float(c)) for a, b, c in self.wheel_matrix)

    @cached_property
    def _inverse_wheel_matrix(self) -> NDArray:
        return _read_only(np.linalg.inv(self.wheel_matrix))

    def wheel_speeds(self, u: float, v: float, omega: float) -> NDArray:
        """Eq. 7: body velocity (u, v [m/s], ω [rad/s]) → three wheel angular speeds [rad/s]."""
        return self.wheel_matrix @ np.array([u, v, omega], dtype=float)

    def body_velocity(self, wheel_speeds: ArrayLike) -> NDArray:
        """Inverse of eq. 7: three wheel angular speeds [rad/s] → (u, v, ω) in the body frame."""
        speeds = np.asarray(wheel_speeds, dtype=float)
        if speeds.shape != (3,):
            raise ValueError(f"expected three wheel speeds, got shape {speeds.shape}")
        return self._inverse_wheel_matrix @ speeds  # the matrix is regular (checked at construction)

    def wheel_speed_constraints(self, max_wheel_speed: float) -> tuple[NDArray, NDArray]:
        """Wheel speed limit |wheel angular speed| ≤ ``max_wheel_speed`` [rad/s] as ``A x ≤ b``.

        ``x`` is the body velocity (u, v, ω); ``A`` has shape (6, 3) and ``b`` shape (6,). The
        constraint is linear in x because eq. 7 is, which is what the NMPC needs.
        """
        if not max_wheel_speed > 0.0:
            raise ValueError(f"max_wheel_speed must be > 0 rad/s, got {max_wheel_speed}")
        m = self.wheel_matrix
        return np.vstack([m, -m]), np.full(6, float(max_wheel_speed))


@dataclass(frozen=True)
class WheelGearing:
    """Conversions between wheel quantities (SI) and motor quantities at the drive.

    Attributes:
        gear_ratio: motor turns per wheel turn (> 0).
        encoder_counts_per_turn: encoder increments per *motor* turn, after quadrature (> 0).
        signs: per wheel, +1 or -1: the sign of a positive motor speed seen as wheel speed, so a
            motor mounted the other way round is corrected here and nowhere else.
    """

    gear_ratio: float
    encoder_counts_per_turn: int
    signs: tuple[int, int, int] = (1, 1, 1)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gear_ratio) and self.gear_ratio > 0.0):
            raise ValueError(f"gear_ratio must be > 0, got {self.gear_ratio!r}")
        if self.encoder_counts_per_turn <= 0:
            raise ValueError(f"encoder_counts_per_turn must be > 0, got {self.encoder_counts_per_turn!r}")
        if len(self.signs) != 3 or any(sign not in (-1, 1) for sign in self.signs):
            raise ValueError(f"signs must be three values of +1 or -1, got {self.signs!r}")

    def motor_rpm(self, wheel_speeds: ArrayLike) -> NDArray:
        """Wheel angular speeds [rad/s] → motor speeds [rpm], with the per-wheel sign."""
        speeds = np.asarray(wheel_speeds, dtype=float)
        return speeds * np.asarray(self.signs) * self.gear_ratio * 60.0 / (2.0 * math.pi)

    def wheel_speeds(self, motor_rpm: ArrayLike) -> NDArray:
        """Motor speeds [rpm] → wheel angular speeds [rad/s], with the per-wheel sign."""
        rpm = np.asarray(motor_rpm, dtype=float)
        return rpm * np.asarray(self.signs) * 2.0 * math.pi / (60.0 * self.gear_ratio)

    def wheel_angles(self, encoder_counts: ArrayLike) -> NDArray:
        """Motor encoder positions [increments] → wheel angles [rad], with the per-wheel sign."""
        counts = np.asarray(encoder_counts, dtype=float)
        turns = counts / (self.encoder_counts_per_turn * self.gear_ratio)
        return turns * np.asarray(self.signs) * 2.0 * math.pi
