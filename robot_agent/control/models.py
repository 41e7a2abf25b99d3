"""The error models of the two controllers, as CasADi expressions (paper, eqs. 13 and 15).

Path following (leader, eq. 13), in the path frame at the virtual vehicle's arc length s, with
θ_b = θ_r (the path tangent) and the robot's velocity along/across the path written from its
body velocity (u, v) (V cos φ = u cos θ_e - v sin θ_e, V sin φ = u sin θ_e + v cos θ_e)::

    ẋ_e =  k(s) ṡ y_e - ṡ + u cos θ_e - v sin θ_e
    ẏ_e = -k(s) ṡ x_e     + u sin θ_e + v cos θ_e
    θ̇_e =  ω - k(s) ṡ                                (ω_b = θ̇_b = k ṡ)
    u_e = (-ṡ + u cos θ_e - v sin θ_e,  u sin θ_e + v cos θ_e,  ω - k ṡ)

Trajectory tracking (follower, eq. 15), in the robot frame, with the reference's speed u_r and
yaw rate ω_r::

    ẋ_e =  ω y_e + u_r cos θ_e - u
    ẏ_e = -ω x_e + u_r sin θ_e - v
    θ̇_e =  ω_r - ω
    u_e = (u_r cos θ_e - u,  u_r sin θ_e - v,  ω_r - ω)

Both are ẋ_e = A x_e + u_e with A skew-symmetric (see :mod:`terminal`).
"""

from __future__ import annotations

from collections.abc import Callable

import casadi


def path_following(state, control, kappa):
    """Eq. 13: (ẋ_e, ẏ_e, θ̇_e), u_e for state (x_e, y_e, θ_e) and control (u, v, ω, ṡ)."""
    x_e, y_e, theta_e = state[0], state[1], state[2]
    u, v, omega, s_dot = control[0], control[1], control[2], control[3]
    along = u * casadi.cos(theta_e) - v * casadi.sin(theta_e)
    across = u * casadi.sin(theta_e) + v * casadi.cos(theta_e)
    u_e = casadi.vertcat(-s_dot + along, across, omega - kappa * s_dot)
    rate = casadi.vertcat(kappa * s_dot * y_e, -kappa * s_dot * x_e, 0) + u_e
    return rate, u_e


def trajectory_tracking(state, control, reference_speed, reference_yaw_rate):
    """Eq. 15: (ẋ_e, ẏ_e, θ̇_e), u_e for state (x_e, y_e, θ_e) and control (u, v, ω)."""
    x_e, y_e, theta_e = state[0], state[1], state[2]
    u, v, omega = control[0], control[1], control[2]
    u_e = casadi.vertcat(
        reference_speed * casadi.cos(theta_e) - u,
        reference_speed * casadi.sin(theta_e) - v,
        reference_yaw_rate - omega,
    )
    rate = casadi.vertcat(omega * y_e, -omega * x_e, 0) + u_e
    return rate, u_e


def rk4(rate: Callable, state, dt):
    """One classical Runge-Kutta step of ``rate(state)`` over ``dt``."""
    k1 = rate(state)
    k2 = rate(state + 0.5 * dt * k1)
    k3 = rate(state + 0.5 * dt * k2)
    k4 = rate(state + dt * k3)
    return state + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
