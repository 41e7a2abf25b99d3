"""Control constraints of the NMPC, all linear in the controls (paper, eq. 10's U).

Per step k the control is c_k = (u, v, ω) in the body frame [m/s, m/s, rad/s], followed for the
leader by ṡ [m/s]. The constraints are:

* wheel speeds through eq. 7: |W (u, v, ω)| ≤ ω_wheel,max, with W the wheel matrix [rad/s per unit];
* body speed: |(u, v)| ≤ v_max, as the polygon of ``speed_polygon_sides`` sides inscribed in the
  circle (so the circle itself is never exceeded; the polygon loses at most 1 - cos(π/n) of speed);
* wheel accelerations between steps: |W (c_k - c_{k-1})| ≤ a_max δ, with c_{-1} the control
  applied last;
* |ω| ≤ ω_max and 0 ≤ ṡ ≤ ṡ_max as simple bounds.

Rows are ordered step by step, so shifting a solution by one step shifts its multipliers too.
The matrix is constant; only the bounds change with δ and the last applied control, which is
why δ can change every cycle without rebuilding anything.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from robot_agent.control.settings import ControlLimitSettings


class ControlConstraints:
    """The linear constraint rows ``lba ≤ A z ≤ uba`` and bounds of a horizon of N controls."""

    def __init__(
        self,
        limits: ControlLimitSettings,
        wheel_matrix: tuple[tuple[float, float, float], ...],
        horizon: int,
        n_controls: int,
    ):
        if n_controls not in (3, 4):
            raise ValueError("controls are (u, v, ω) or (u, v, ω, ṡ)")
        self.limits = limits
        self.horizon = horizon
        self.n_controls = n_controls
        self.wheel = np.array(wheel_matrix, dtype=float)  # (wheels, 3): body velocity -> wheel speeds [rad/s]
        sides = limits.speed_polygon_sides
        angles = np.pi * np.arange(sides // 2) / (sides // 2)
        self.polygon = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(len(angles))])
        self.polygon_bound = limits.max_speed * math.cos(math.pi / sides)
        per_step = np.vstack([self.wheel, self.polygon])  # rows acting on c_k alone
        self.rows_per_step = len(per_step) + len(self.wheel)  # + the wheel acceleration rows
        n, m = horizon, n_controls
        a = np.zeros((n * self.rows_per_step, n * m))
        for k in range(n):
            row = k * self.rows_per_step
            a[row : row + len(per_step), k * m : k * m + 3] = per_step
            accel = row + len(per_step)
            a[accel : accel + len(self.wheel), k * m : k * m + 3] = self.wheel
            if k > 0:
                a[accel : accel + len(self.wheel), (k - 1) * m : (k - 1) * m + 3] = -self.wheel
        self.matrix = a
        current = np.zeros((self.rows_per_step, n_controls))
        current[: len(per_step), :3] = per_step
        current[len(per_step) :, :3] = self.wheel
        previous = np.zeros((self.rows_per_step, n_controls))
        previous[len(per_step) :, :3] = -self.wheel
        self.step_rows = (current, previous)
        """One step's rows as ``current @ c_k + previous @ c_{k-1}`` (the first step has no c_{-1})."""
        static_upper = np.concatenate(
            [np.full(len(self.wheel), limits.max_wheel_speed), np.full(len(angles), self.polygon_bound)]
        )
        per_step_upper = np.concatenate([static_upper, np.zeros(len(self.wheel))])
        self._upper_template = np.tile(per_step_upper, horizon)
        upper = [limits.max_speed, limits.max_speed, limits.max_yaw_rate]
        lower = [-limits.max_speed, -limits.max_speed, -limits.max_yaw_rate]
        if m == 4:
            upper.append(limits.max_path_rate)
            lower.append(0.0)
        self.lbx = np.tile(lower, n)
        self.ubx = np.tile(upper, n)
        # (lba; uba) is affine in (δ, c_{-1}): M (1, δ, u, v, ω) with M of finite numbers, so
        # that the bounds are one product a cycle (each numpy call costs tens of µs after the
        # loop's sleep).
        wheels, self._rows = len(self.wheel), len(self._upper_template)
        wheel_steps = np.zeros(self._rows)
        wheel_steps.reshape(-1, self.rows_per_step)[:, -wheels:] = limits.max_wheel_acceleration
        first = np.zeros((len(wheel_steps), 3))
        first[self.rows_per_step - wheels : self.rows_per_step] = self.wheel  # c_{-1} through eq. 7
        self._bounds_map = np.vstack(
            [
                np.column_stack([-self._upper_template, -wheel_steps, first]),
                np.column_stack([self._upper_template, wheel_steps, first]),
            ]
        )

    def bounds(self, dt: float, last_control: NDArray) -> tuple[NDArray, NDArray]:
        """(lba, uba) for step length ``dt`` [s] after applying ``last_control`` (u, v, ω): the
        wheel steps within ±a_max δ, the first from the wheels' speeds of ``last_control``."""
        both = self._bounds_map @ (1.0, dt, float(last_control[0]), float(last_control[1]), float(last_control[2]))
        return both[: self._rows], both[self._rows :]

    def violation(self, z: NDArray, lower: NDArray, upper: NDArray) -> float:
        """Largest constraint violation of the flattened controls ``z`` (0 when feasible).

        ``lower``, ``upper`` are the row bounds from :meth:`bounds` for this step.
        """
        rows = self.matrix @ z
        return float(
            max(
                np.max(lower - rows, initial=0.0),
                np.max(rows - upper, initial=0.0),
                np.max(self.lbx - z, initial=0.0),
                np.max(z - self.ubx, initial=0.0),
            )
        )

    def clamp(self, command: NDArray, last_control: NDArray, dt: float) -> NDArray:
        """The feasible control nearest in spirit to ``command`` for one step (fallback use).

        The change of wheel speeds is scaled down as a whole until no wheel changes by more than
        a_max δ, then the wheel speeds as a whole until none exceeds ω_wheel,max (exact through
        eq. 7; the first keeps the direction of the change, the second that of the command),
        then the body speed and yaw rate are
        scaled into their limits. These last scalings keep the wheel speed limits; they may
        exceed the acceleration limit, but only by slowing the robot down.
        """
        command = np.array(command, dtype=float)
        last = np.asarray(last_control, dtype=float)[:3]
        body = np.nan_to_num(command[:3], nan=0.0, posinf=0.0, neginf=0.0)
        wheels = self.wheel @ body
        last_wheels = self.wheel @ last
        step = self.limits.max_wheel_acceleration * dt
        change = wheels - last_wheels
        largest = float(np.max(np.abs(change)))
        if largest > step:
            wheels = last_wheels + change * (step / largest)
        largest = float(np.max(np.abs(wheels)))
        if largest > self.limits.max_wheel_speed:
            wheels = wheels * (self.limits.max_wheel_speed / largest)
        body = (
            np.linalg.lstsq(self.wheel, wheels, rcond=None)[0]
            if len(wheels) > 3
            else np.linalg.solve(self.wheel, wheels)
        )
        speed = float(np.max(np.abs(self.polygon[:, :2] @ body[:2])))
        if speed > self.polygon_bound:
            body[:2] *= self.polygon_bound / speed
        body[2] = float(np.clip(body[2], -self.limits.max_yaw_rate, self.limits.max_yaw_rate))
        command[:3] = body
        if len(command) == 4:
            command[3] = float(np.clip(np.nan_to_num(command[3]), 0.0, self.limits.max_path_rate))
        return command
