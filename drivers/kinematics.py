"""Kinematics of an omnidirectional robot on n omni wheels (paper, section III, eq. 7 for n).

Frames and units
----------------
* World frame: pose (x, y, θ) in m, m, rad; θ is the angle of the body axis X_m (eq. 6).
* Body frame: velocity (u, v, ω) in m/s, m/s, rad/s, with u along X_m (the robot's front and
  the camera's 0°), v along Y_m (its left).
* Wheels: rim speeds q̇ in m/s (eq. 7: wheel radius × wheel angular speed) and wheel angular
  speeds in rad/s. Motor rpm and encoder counts are the job of :class:`WheelGearing`.

One wheel, one row
------------------
A wheel whose contact point is at distance d in direction α from the robot's centre and which,
turning forwards, drives the robot along the direction ρ (its rolling direction) has the rim speed

    q̇ = cos ρ · u + sin ρ · v + d sin(ρ - α) · ω

(the velocity of the contact point, (u - ω y, v + ω x), projected on the rolling direction).
Stacking one row per wheel gives eq. 7 as an n × 3 matrix W. For the paper's robot, three
wheels at distance L_w rolling at δ, 180° - δ and -90° (mounted 90° clockwise of that), the
rows are eq. 7 as the paper writes it::

    [q̇1]   [ cos δ   sin δ   L_w ] [u]
    [q̇2] = [-cos δ   sin δ   L_w ] [v]
    [q̇3]   [   0      -1     L_w ] [ω]

(:func:`paper_layout`; the angles are evaluated in degrees so that 90°, 180° and their kin are
exact, and the matrix is the paper's formula to the last bit). For δ = 30°:

=====  =========================  ======================================
wheel  mounted at (body frame)    rolls towards, for a positive speed
=====  =========================  ======================================
1      -60° (front right)         +30° = δ (forward, a little left)
2      +60° (front left)          +150° = 180° - δ (back, a little left)
3      180° (rear)                -90° (to the right)
=====  =========================  ======================================

The layout must produce every body motion: W has rank 3, checked at construction (the ω column
scaled by the largest wheel distance, so the test does not depend on the robot's size). With more
than three wheels, W⁻¹ becomes a least-squares inverse, and what the wheels did that no rigid
motion explains (their residual) means that some of them slip (:meth:`OmniKinematics.fit`).

A robot built with wheel 1 *at* +30° has its drive frame turned by 90° and drives sideways when
told to go forward: ``docs/wheel-geometry.md`` has the drawings (the paper's three wheels, the
four-wheel X and + layouts), and ``omni-calibrate wheels --ground`` measures the turn with the camera.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

# Smallest ratio of eq. 7's smallest to largest singular value (its ω column scaled by the
# largest wheel distance) we accept: below it the wheels cannot produce every body motion with
# bounded speeds.
_MIN_SINGULAR_RATIO = 1e-3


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
        wheel: 1 ... n (the row of eq. 7).
        position_deg: direction of the wheel's contact point from the robot centre [deg, (-180, 180]].
        rolling_deg: direction a positive wheel speed drives the robot at that wheel [deg, (-180, 180]].
    """

    wheel: int
    position_deg: float
    rolling_deg: float


def _read_only(array: NDArray) -> NDArray:
    array.setflags(write=False)
    return array


def _wrapped_degrees(angle_deg: float) -> float:
    """``angle_deg`` in (-180, 180], rounded to 1e-9 so 180 stays 180."""
    degrees = round(math.degrees(math.atan2(math.sin(math.radians(angle_deg)), math.cos(math.radians(angle_deg)))), 9)
    return 180.0 if degrees == -180.0 else degrees + 0.0


def cos_sin_degrees(angle_deg: float) -> tuple[float, float]:
    """(cos, sin) of ``angle_deg`` [deg], exact at multiples of 90° and symmetric about them: the
    angle is folded into (-90°, 90°) before it becomes radians, so cos 150° is -cos 30° to the
    bit (eq. 7's rows for the paper's layout are its formula exactly)."""
    a = angle_deg % 360.0
    exact = {0.0: (1.0, 0.0), 90.0: (0.0, 1.0), 180.0: (-1.0, 0.0), 270.0: (0.0, -1.0)}
    if a in exact:
        return exact[a]
    if a < 90.0:
        r = math.radians(a)
        return math.cos(r), math.sin(r)
    if a < 270.0:  # cos a = -cos(180° - a), sin a = sin(180° - a)
        c, s = cos_sin_degrees(180.0 - a)
        return -c, s
    r = math.radians(360.0 - a)  # cos a = cos(360° - a), sin a = -sin(360° - a)
    return math.cos(r), -math.sin(r)


@dataclass(frozen=True)
class Wheel:
    """One omni wheel in the body frame.

    Attributes:
        angle_deg: direction of its contact point from the robot's centre [deg] (α).
        distance: its contact point's distance from the robot's centre [m] (d, ≥ 0).
        rolling_deg: the direction a positive wheel speed drives the robot at the wheel [deg] (ρ);
            90° counter-clockwise of ``angle_deg`` for a wheel whose axle points at the centre.
        radius: the wheel's radius [m].
    """

    angle_deg: float
    distance: float
    rolling_deg: float
    radius: float

    def __post_init__(self) -> None:
        for name in ("angle_deg", "distance", "rolling_deg", "radius"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
        if self.distance < 0.0:
            raise ValueError(f"distance must be >= 0 m, got {self.distance}")
        if self.radius <= 0.0:
            raise ValueError(f"radius must be > 0 m, got {self.radius}")

    @classmethod
    def at(cls, x: float, y: float, rolling_deg: float, radius: float) -> Wheel:
        """A wheel whose contact point is at (x, y) [m] in the body frame."""
        return cls(math.degrees(math.atan2(y, x)), math.hypot(x, y), rolling_deg, radius)

    @property
    def position(self) -> tuple[float, float]:
        """Its contact point (x, y) in the body frame [m]."""
        c, s = cos_sin_degrees(self.angle_deg)
        return self.distance * c, self.distance * s

    @property
    def rim_row(self) -> tuple[float, float, float]:
        """Its row of eq. 7: rim speed [m/s] = row · (u, v, ω)."""
        c, s = cos_sin_degrees(self.rolling_deg)
        return c, s, self.distance * cos_sin_degrees(self.rolling_deg - self.angle_deg)[1]


def paper_layout(delta_deg: float, wheel_distance: float, wheel_radius: float) -> OmniKinematics:
    """The paper's robot (eq. 7): three wheels at ``wheel_distance`` [m] rolling towards δ,
    180° - δ and -90° [deg], each mounted 90° clockwise of its rolling direction."""
    rolling = (delta_deg, 180.0 - delta_deg, -90.0)
    return OmniKinematics(tuple(Wheel(r - 90.0, wheel_distance, r, wheel_radius) for r in rolling))


@dataclass(frozen=True)
class Fit:
    """Wheel motion read as a rigid body motion (:meth:`OmniKinematics.fit`).

    Attributes:
        body: (u, v, ω) [m/s, m/s, rad/s], or a displacement (Δx, Δy, Δθ) [m, m, rad] for wheel turns.
        residual: root mean square over the wheels of the rim speed [m/s] (or rim distance [m])
            that no rigid motion explains: 0 for three wheels, above the encoders' noise for more
            when some wheels slip.
    """

    body: NDArray
    residual: float


@dataclass(frozen=True)
class OmniKinematics:
    """Eq. 7 and its inverse for one robot: ``wheels`` in wheel order (the drives' order).

    Raises ``ValueError`` (one line) for fewer than three wheels or a layout that cannot produce
    every body motion.
    """

    wheels: tuple[Wheel, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "wheels", tuple(self.wheels))
        if len(self.wheels) < 3:
            raise ValueError(f"an omnidirectional robot needs at least three wheels, got {len(self.wheels)}")
        reach = max(wheel.distance for wheel in self.wheels)
        if reach == 0.0:
            raise ValueError("every wheel is at the centre: the wheels cannot turn the robot")
        scaled = np.array(self.rim_matrix) / np.array([1.0, 1.0, reach])
        _, sigma, rows = np.linalg.svd(scaled)
        if sigma[-1] < _MIN_SINGULAR_RATIO * sigma[0]:
            motion = rows[-1] / np.array([1.0, 1.0, reach])  # back to (u, v, ω)
            motion = motion / motion[np.argmax(np.abs(motion))] + 0.0  # its largest part +1
            u, v, omega = motion
            rank = int(np.sum(sigma > _MIN_SINGULAR_RATIO * sigma[0]))
            raise ValueError(
                "the wheels cannot produce every body motion: no wheel speeds drive the body at "
                f"(u, v, ω) ∝ ({u:+.2f}, {v:+.2f}, {omega:+.2f}) (eq. 7's matrix has rank {rank}, not 3)"
            )

    @property
    def count(self) -> int:
        """The number of wheels (n)."""
        return len(self.wheels)

    @cached_property
    def rim_matrix(self) -> NDArray:
        """Eq. 7's n × 3 matrix: rim speeds [m/s] = matrix @ (u, v, ω) (read-only, built once)."""
        return _read_only(np.array([wheel.rim_row for wheel in self.wheels]))

    def wheel_mounts(self) -> tuple[WheelMount, ...]:
        """Each wheel's mounting direction and rolling direction, in degrees in (-180, 180]."""
        return tuple(
            WheelMount(number, _wrapped_degrees(wheel.angle_deg), _wrapped_degrees(wheel.rolling_deg))
            for number, wheel in enumerate(self.wheels, start=1)
        )

    @cached_property
    def wheel_matrix(self) -> NDArray:
        """Body velocity (u, v, ω) → wheel angular speeds [rad/s]: eq. 7, row by row divided by
        each wheel's radius (n × 3)."""
        radii = np.array([[wheel.radius] for wheel in self.wheels])
        return _read_only(self.rim_matrix / radii)

    @cached_property
    def wheel_rows(self) -> tuple[tuple[float, float, float], ...]:
        """:attr:`wheel_matrix` as plain numbers, one (u, v, ω) row per wheel: what the NMPC's
        wheel constraints are built from (the controller does not import the drivers)."""
        return tuple((float(a), float(b), float(c)) for a, b, c in self.wheel_matrix)

    @cached_property
    def _inverse_wheel_matrix(self) -> NDArray:
        # Three wheels: the inverse itself (the paper's figures stay those of eq. 7 inverted);
        # more: the least-squares inverse (the matrix has rank 3, checked at construction).
        matrix = self.wheel_matrix
        return _read_only(np.linalg.inv(matrix) if self.count == 3 else np.linalg.pinv(matrix))

    @cached_property
    def inverse_rows(self) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """The rows of eq. 7's (least-squares) inverse as floats: the loop's odometry maps the
        wheel turns through them in plain Python once a cycle (right after the loop's sleep, a
        3 × 3 numpy product cost 78 µs in a slow phase of this machine: bench/cold_steps.py)."""
        rows = tuple(tuple(float(value) for value in row) for row in self._inverse_wheel_matrix)
        return rows[0], rows[1], rows[2]

    def wheel_speeds(self, u: float, v: float, omega: float) -> NDArray:
        """Eq. 7: body velocity (u, v [m/s], ω [rad/s]) → n wheel angular speeds [rad/s].

        The rows in floats, one array made of the result: the loop's command goes through it
        once a cycle, where numpy's product of the matrix and an array made of (u, v, ω) cost
        twice as much in a slow phase (``bench/cold_steps.py``)."""
        u, v, omega = float(u), float(v), float(omega)
        return np.array([a * u + b * v + c * omega for a, b, c in self.wheel_rows])

    def body_velocity_of(self, wheel_speeds: Sequence[float]) -> tuple[float, float, float]:
        """:meth:`body_velocity` of n floats, in floats (``inverse_rows``): for what runs once a
        cycle or a frame, where numpy's product on three numbers costs more than the arithmetic."""
        if len(wheel_speeds) != self.count:
            raise ValueError(f"expected {self.count} wheel speeds, got {len(wheel_speeds)}")
        u, v, omega = (sum(w * t for w, t in zip(row, wheel_speeds, strict=True)) for row in self.inverse_rows)
        return u, v, omega

    def body_velocity(self, wheel_speeds: ArrayLike) -> NDArray:
        """Eq. 7 inverted (least squares for more than three wheels): n wheel angular speeds
        [rad/s] → (u, v, ω) in the body frame (or wheel turns [rad] → a body displacement)."""
        speeds = np.asarray(wheel_speeds, dtype=float)
        if speeds.shape != (self.count,):
            raise ValueError(f"expected {self.count} wheel speeds, got shape {speeds.shape}")
        return self._inverse_wheel_matrix @ speeds

    def fit(self, wheel_speeds: ArrayLike) -> Fit:
        """:meth:`body_velocity` and what of the wheels' motion it leaves unexplained
        (:attr:`Fit.residual`, at the rims)."""
        speeds = np.asarray(wheel_speeds, dtype=float)
        body = self.body_velocity(speeds)
        if self.count == 3:
            return Fit(body, 0.0)
        radii = np.array([wheel.radius for wheel in self.wheels])
        rims = (speeds - self.wheel_matrix @ body) * radii
        return Fit(body, float(np.sqrt(np.mean(rims * rims))))

    def wheel_speed_constraints(self, max_wheel_speed: float) -> tuple[NDArray, NDArray]:
        """Wheel speed limit |wheel angular speed| ≤ ``max_wheel_speed`` [rad/s] as ``A x ≤ b``.

        ``x`` is the body velocity (u, v, ω); ``A`` has shape (2n, 3) and ``b`` shape (2n,). The
        constraint is linear in x because eq. 7 is, which is what the NMPC needs.
        """
        if not max_wheel_speed > 0.0:
            raise ValueError(f"max_wheel_speed must be > 0 rad/s, got {max_wheel_speed}")
        m = self.wheel_matrix
        return np.vstack([m, -m]), np.full(2 * self.count, float(max_wheel_speed))


@dataclass(frozen=True)
class WheelGearing:
    """Conversions between wheel quantities (SI) and motor quantities at the drives, per wheel.

    Attributes:
        gear_ratios: per wheel, motor turns per wheel turn (> 0).
        encoder_counts: per wheel, encoder increments per *motor* turn, after quadrature (> 0).
        signs: per wheel, +1 or -1: the sign of a positive motor speed seen as wheel speed, so a
            motor mounted the other way round is corrected here and nowhere else.
    """

    gear_ratios: tuple[float, ...]
    encoder_counts: tuple[int, ...]
    signs: tuple[int, ...]

    def __post_init__(self) -> None:
        for name in ("gear_ratios", "encoder_counts", "signs"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        n = len(self.signs)
        if n < 3 or len(self.gear_ratios) != n or len(self.encoder_counts) != n:
            raise ValueError(
                f"one gear ratio, encoder resolution and sign per wheel, got {len(self.gear_ratios)}, "
                f"{len(self.encoder_counts)} and {n}"
            )
        if not all(math.isfinite(ratio) and ratio > 0.0 for ratio in self.gear_ratios):
            raise ValueError(f"gear ratios must be > 0, got {list(self.gear_ratios)}")
        if not all(isinstance(counts, int) and counts > 0 for counts in self.encoder_counts):
            raise ValueError(f"encoder_counts_per_turn must be > 0, got {list(self.encoder_counts)}")
        if any(sign not in (-1, 1) for sign in self.signs):
            raise ValueError(f"signs must be +1 or -1, got {list(self.signs)}")

    @classmethod
    def uniform(
        cls, gear_ratio: float, encoder_counts_per_turn: int, signs: tuple[int, ...] = (1, 1, 1)
    ) -> WheelGearing:
        """The same gear and encoder on every wheel (one wheel per sign)."""
        n = len(signs)
        return cls((gear_ratio,) * n, (encoder_counts_per_turn,) * n, signs)

    @property
    def count(self) -> int:
        return len(self.signs)

    @cached_property
    def _arrays(self) -> tuple[NDArray, NDArray, NDArray]:
        # (signs, gear ratios, increments per wheel turn), built once: these conversions run
        # several times a cycle, and the tuples' conversion to arrays was most of their time.
        gears = np.array(self.gear_ratios, dtype=float)
        counts = np.array(self.encoder_counts, dtype=float) * gears
        return _read_only(np.array(self.signs, dtype=float)), _read_only(gears), _read_only(counts)

    def motor_rpm(self, wheel_speeds: ArrayLike) -> NDArray:
        """Wheel angular speeds [rad/s] → motor speeds [rpm], with the per-wheel sign."""
        wheels = np.asarray(wheel_speeds, dtype=float)
        return np.array(self.motor_rpm_of(wheels.ravel().tolist()), dtype=float).reshape(wheels.shape)

    def motor_rpm_of(self, wheel_speeds: Sequence[float]) -> list[float]:
        """:meth:`motor_rpm` of one speed a wheel [rad/s], in floats: the drives' conversion every
        cycle, where numpy's operations on three numbers cost more than the arithmetic."""
        return [
            wheel * sign * gear * 60.0 / (2.0 * math.pi)
            for wheel, sign, gear in zip(wheel_speeds, self.signs, self.gear_ratios, strict=True)
        ]

    def wheel_speeds(self, motor_rpm: ArrayLike) -> NDArray:
        """Motor speeds [rpm] → wheel angular speeds [rad/s], with the per-wheel sign."""
        signs, gears, _ = self._arrays
        return np.asarray(motor_rpm, dtype=float) * signs * 2.0 * math.pi / (60.0 * gears)

    def wheel_angles(self, encoder_counts: ArrayLike) -> NDArray:
        """Motor encoder positions [increments] → wheel angles [rad], with the per-wheel sign."""
        signs, _, per_wheel_turn = self._arrays
        return np.asarray(encoder_counts, dtype=float) / per_wheel_turn * signs * 2.0 * math.pi

    def wheel_angles_of(self, encoder_counts: Sequence[float]) -> list[float]:
        """:meth:`wheel_angles` of one position a motor, in floats (the same arithmetic)."""
        return [
            float(counts) / (float(encoder) * gear) * sign * 2.0 * math.pi
            for counts, encoder, gear, sign in zip(
                encoder_counts, self.encoder_counts, self.gear_ratios, self.signs, strict=True
            )
        ]
