"""The terminal controller of eq. 14 and the stability condition (12), for both error models.

With V = ½ x_e' x_e (eq. 11) and u_e = -K x_e, K = diag(α, β, γ) (eq. 14), both error models
(eqs. 13 and 15) have the form ẋ_e = A x_e + u_e with A skew-symmetric, so x_e' A x_e = 0 and

    V̇ + F = x_e' u_e + x_e' Q x_e + u_e' R u_e = Σ_i (q_i + r_i g_i² - g_i) x_i²,

which is ≤ 0 for every state exactly when q_i + r_i g_i² - g_i ≤ 0 for each i. For Table I with
α = β = γ = 2 the three margins are -0.6 (leader), -0.2 (follower 1) and -1.1 (follower 2): condition
(12) holds everywhere, and the terminal region Ω is limited only by the input constraints
(the terminal controller's command must be feasible there). ``tests/test_terminal_and_timing.py``
checks it numerically with the nonlinear error models.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import casadi
import numpy as np
from numpy.typing import NDArray

from robot_agent.control.models import path_following, rk4, trajectory_tracking
from robot_agent.control.settings import TerminalGains, Weights


def condition_12_margins(weights: Weights, gains: TerminalGains) -> NDArray:
    """q_i + r_i g_i² - g_i per error coordinate; condition (12) holds iff all are ≤ 0."""
    q, r, g = np.array(weights.q), np.array(weights.r), np.array(gains.vector)
    return q + r * g * g - g


def discrete_condition_12_margin(
    weights: Weights,
    gains: TerminalGains,
    dt: float,
    role: str,
    references: Sequence[tuple[float, float]],
) -> float:
    """Condition (12) for the controller's own step: the largest eigenvalue of

        S = ½ (Mᵀ M - I) + δ (Q + K R K),

    where M is the step x_k ↦ x_k+1 (the model's RK4 over ``dt``, with eq. 14's command computed
    at x_k and held, as the NMPC's piecewise-constant controls are) linearized at x_e = 0. Near
    the origin V(x_k+1) - V(x_k) + δ F(x_k, u_k) = x_kᵀ S x_k, so (12) holds there for every
    state exactly when the result is ≤ 0; it is that excess per ‖x‖² when positive.

    ``role`` is "leader" (eq. 13; ``references`` are (path curvature κ [1/m], ṡ [m/s]) pairs)
    or "follower" (eq. 15; (reference speed u_r [m/s], yaw rate ω_r [rad/s]) pairs). The worst
    reference counts. In continuous time the skew-symmetric A drops out; over a step it does not.
    """
    if role not in ("leader", "follower"):
        raise ValueError(f"role must be leader or follower, got {role!r}")
    k = np.array(gains.vector)
    stage = dt * np.diag(np.array(weights.q) + np.array(weights.r) * k * k)
    held = _held_step(role, dt)
    worst = -math.inf
    for first, second in references:

        def step(x: NDArray, first: float = first, second: float = second) -> NDArray:
            if role == "leader":  # (κ, ṡ): the command of eq. 14, the model's reference κ
                command, reference = leader_terminal_control(x, first, gains, second), casadi.DM(first)
            else:  # (u_r, ω_r), both the command's and the model's
                command, reference = follower_terminal_control(x, first, second, gains), casadi.DM([first, second])
            return np.asarray(held(x, command, reference)).ravel()

        h = 1e-6
        m = np.column_stack([(step(h * e) - step(-h * e)) / (2 * h) for e in np.eye(3)])
        worst = max(worst, float(np.linalg.eigvalsh(0.5 * (m.T @ m - np.eye(3)) + stage)[-1]))
    return worst


def _held_step(role: str, dt: float) -> casadi.Function:
    """(x_k, command, reference) ↦ x_k+1: the model's RK4 step over ``dt`` with the command held,
    as the NMPC steps (eq. 13 for the leader, reference κ; eq. 15 for a follower, reference
    (u_r, ω_r)). One CasADi function, built once per check: evaluating the model's expressions
    on numbers one at a time cost 0.2 s of every agent start (several seconds on a slow computer)."""
    x = casadi.SX.sym("x", 3)
    if role == "leader":
        command, reference = casadi.SX.sym("command", 4), casadi.SX.sym("kappa")

        def rate(state):
            return path_following(state, command, reference)[0]

    else:
        command, reference = casadi.SX.sym("command", 3), casadi.SX.sym("reference", 2)

        def rate(state):
            return trajectory_tracking(state, command, reference[0], reference[1])[0]

    return casadi.Function("held_step", [x, command, reference], [rk4(rate, x, dt)])


def leader_terminal_control(error: NDArray, kappa: float, gains: TerminalGains, desired_speed: float) -> NDArray:
    """Eq. 14 for the path-following model (eq. 13): (u, v, ω, ṡ) with u_e = -K x_e.

    ``error`` is (x_e, y_e, θ_e) in the path frame at the virtual vehicle [m, m, rad]; ṡ is the
    desired speed, the robot's velocity along and across the path then follows from u_e.
    """
    x_e, y_e, theta_e = (float(v) for v in error)
    s_dot = desired_speed
    along = s_dot - gains.alpha * x_e  # velocity along the tangent, from u_e1 = -α x_e
    across = -gains.beta * y_e  # from u_e2 = -β y_e
    omega = kappa * s_dot - gains.gamma * theta_e  # from u_e3 = ω - k ṡ = -γ θ_e
    c, s = math.cos(theta_e), math.sin(theta_e)
    # (along, across) = R(θ_e) (u, v): body velocity seen in the path frame.
    return np.array([c * along + s * across, -s * along + c * across, omega, s_dot])


def follower_terminal_control(
    error: NDArray, reference_speed: float, reference_yaw_rate: float, gains: TerminalGains
) -> NDArray:
    """Eq. 14 for the tracking model (eq. 15): (u, v, ω) with u_e = -K x_e.

    ``error`` is (x_e, y_e, θ_e) of the reference in the robot frame [m, m, rad].
    """
    x_e, y_e, theta_e = (float(v) for v in error)
    return np.array(
        [
            reference_speed * math.cos(theta_e) + gains.alpha * x_e,
            reference_speed * math.sin(theta_e) + gains.beta * y_e,
            reference_yaw_rate + gains.gamma * theta_e,
        ]
    )
