"""The follower's NMPC: tracking its own reference trajectory (paper, IV-B, eq. 15).

The state is the error of the reference pose seen from the robot, x_e = R(θ)'(p_r - p) and
θ_e = θ_r - θ; the decision variables per step are the body velocity (u, v, ω). Over the
horizon the reference's speed u_i,r and yaw rate ω_i,r (eqs. 4-5, from
:func:`robot_agent.geometry.follower_reference` on this follower's own δ grid) are parameters,
one pair per step. The cost is eq. 9 with F = x_e' Q x_e + u_e' R u_e, integrated as Σ δ F,
plus the terminal penalty V = ½ x_e' x_e (eq. 11); the fallback is the terminal controller of
eq. 14.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi
import numpy as np
from numpy.typing import NDArray

from robot_agent.control.models import rk4, trajectory_tracking
from robot_agent.control.mpc import ModelPredictiveController, Solution
from robot_agent.control.settings import MPCSettings
from robot_agent.control.terminal import follower_terminal_control
from robot_agent.geometry import FollowerReference
from robot_agent.geometry.angles import wrap_angle

_DT, _SPEED, _YAW_RATE = 0, 1, 2


@dataclass(frozen=True)
class FollowerSolution(Solution):
    """A follower solve; ``errors`` are (x_e, y_e, θ_e) in the robot frame [m, m, rad]."""


def tracking_error(pose: tuple[float, float, float], x_r: float, y_r: float, theta_r: float) -> NDArray:
    """(x_e, y_e, θ_e): the reference pose seen from the robot (eq. 15's state)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = x_r - pose[0], y_r - pose[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, wrap_angle(theta_r - pose[2])])


class FollowerMPC(ModelPredictiveController):
    """Trajectory-tracking NMPC of a follower; build once, then ``solve`` each cycle."""

    def __init__(self, settings: MPCSettings) -> None:
        sqrt_q = np.sqrt(settings.weights.q)
        sqrt_r = np.sqrt(settings.weights.r)

        # State (x_e, y_e, θ_e); control (u, v, ω); parameters q_k = (δ, u_r,k, ω_r,k).
        def step(x, c, q):
            def rate(state):
                xdot, _ = trajectory_tracking(state, c, q[_SPEED], q[_YAW_RATE])
                return xdot

            return rk4(rate, x, q[_DT])

        def stage_residual(x, c, q):
            _, u_e = trajectory_tracking(x, c, q[_SPEED], q[_YAW_RATE])
            return casadi.sqrt(q[_DT]) * casadi.vertcat(sqrt_r * u_e, sqrt_q * x)

        def terminal_residual(x):
            return math.sqrt(0.5) * x  # eq. 11: V = ½ x_e' x_e

        super().__init__(settings, 3, 3, 3, step, stage_residual, terminal_residual, "follower")

    def solve(self, pose: tuple[float, float, float], reference: FollowerReference, dt: float) -> FollowerSolution:
        """One NMPC step from the robot ``pose`` (x, y, θ) [m, m, rad], world frame.

        ``reference`` holds the follower's reference at the N + 1 instants t_k + jδ, j = 0…N
        (arrays; entry 0 is now), e.g. ``follower_reference`` over the leader's predicted s_c.
        ``dt`` is this cycle's step length δ_k [s].
        """
        n = self.settings.horizon
        speeds = np.asarray(reference.u, dtype=float)
        yaw_rates = np.asarray(reference.omega, dtype=float)
        if speeds.shape[0] < n + 1 or yaw_rates.shape[0] < n + 1:
            raise ValueError(f"the reference must have N + 1 = {n + 1} points, got {speeds.shape[0]}")
        error = tracking_error(pose, *reference.pose(0))
        parameters = np.empty((3, n))  # q_k = (δ, u_r,k, ω_r,k) as columns
        parameters[_DT], parameters[_SPEED], parameters[_YAW_RATE] = dt, speeds[:n], yaw_rates[:n]

        def terminal() -> NDArray:
            return follower_terminal_control(error, float(speeds[0]), float(yaw_rates[0]), self.settings.terminal)

        plan, states, stats = self._optimize(error, parameters, dt, terminal)
        return FollowerSolution(command=plan[0].copy(), controls=plan, errors=states, dt=dt, stats=stats)

    @staticmethod
    def predicted_poses(solution: FollowerSolution, reference: FollowerReference) -> NDArray:
        """World poses (x, y, θ) of the predicted trajectory, shape (N + 1, 3)."""
        n = solution.errors.shape[0]
        x_r, y_r = np.asarray(reference.x)[:n], np.asarray(reference.y)[:n]
        theta_r = np.asarray(reference.theta)[:n]
        x_e, y_e, theta_e = solution.errors.T
        theta = theta_r - theta_e
        c, s = np.cos(theta), np.sin(theta)
        return np.column_stack([x_r - (c * x_e - s * y_e), y_r - (s * x_e + c * y_e), theta])
