"""Condition (12) for Table I with eq. 14's gains, checked on the nonlinear error models; δ_k."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot_agent.control import TABLE_I, TerminalGains
from robot_agent.control.terminal import (
    condition_12_margins,
    discrete_condition_12_margin,
    follower_terminal_control,
    leader_terminal_control,
)
from robot_agent.runtime.timing import SamplingPeriod, SamplingSettings


def leader_rate(error, command, kappa):
    """Eq. 13 with its u_e, in numpy."""
    x_e, y_e, theta_e = error
    u, v, omega, s_dot = command
    u_e = np.array(
        [
            -s_dot + u * math.cos(theta_e) - v * math.sin(theta_e),
            u * math.sin(theta_e) + v * math.cos(theta_e),
            omega - kappa * s_dot,
        ]
    )
    return np.array([kappa * s_dot * y_e, -kappa * s_dot * x_e, 0.0]) + u_e, u_e


def follower_rate(error, command, u_r, omega_r):
    """Eq. 15 with its u_e, in numpy."""
    x_e, y_e, theta_e = error
    u, v, omega = command
    u_e = np.array([u_r * math.cos(theta_e) - u, u_r * math.sin(theta_e) - v, omega_r - omega])
    return np.array([omega * y_e, -omega * x_e, 0.0]) + u_e, u_e


@pytest.mark.parametrize("agent", ["leader", "follower1", "follower2"])
def test_condition_12_holds_for_table_i(agent):
    weights, gains = TABLE_I[agent], TerminalGains()
    margins = condition_12_margins(weights, gains)
    assert np.all(margins <= 0.0)
    expected = {"leader": -0.6, "follower1": -0.2, "follower2": -1.1}[agent]
    np.testing.assert_allclose(margins, expected)
    q, r = np.diag(weights.q), np.diag(weights.r)
    rng = np.random.default_rng(12)
    worst = -np.inf
    for _ in range(2000):
        error = rng.uniform([-0.5, -0.5, -1.0], [0.5, 0.5, 1.0])
        if agent == "leader":
            kappa = rng.uniform(-1.4, 1.4)
            command = leader_terminal_control(error, kappa, gains, 0.4)
            rate, u_e = leader_rate(error, command, kappa)
        else:
            u_r, omega_r = rng.uniform(0.0, 1.0), rng.uniform(-1.0, 1.0)
            command = follower_terminal_control(error, u_r, omega_r, gains)
            rate, u_e = follower_rate(error, command, u_r, omega_r)
        np.testing.assert_allclose(u_e, -np.array(gains.vector) * error, atol=1e-12)  # eq. 14
        v_dot = error @ rate  # V = ½ x_e' x_e, eq. 11
        stage = error @ q @ error + u_e @ r @ u_e
        bound = float(margins @ error**2)
        assert v_dot + stage == pytest.approx(bound, abs=1e-12)
        worst = max(worst, v_dot + stage)
    assert worst <= 0.0


def test_weak_gains_violate_condition_12():
    from robot_agent.control import Weights

    assert np.any(condition_12_margins(Weights((1, 1, 1), (0.1, 0.1, 0.1)), TerminalGains(0.5, 2, 2)) > 0)


def test_sampling_period_follows_the_mean_cycle_with_margin_and_bounds():
    period = SamplingPeriod(SamplingSettings(window=4, margin=0.25, minimum=0.02, maximum=0.1, initial=0.05))
    assert period.period == 0.05
    for _ in range(4):
        period.record(0.04)
    assert period.period == pytest.approx(0.05)
    for _ in range(4):
        period.record(0.001)
    assert period.period == 0.02  # lower bound
    for _ in range(4):
        period.record(1.0)
    assert period.period == 0.1  # upper bound
    assert period.overruns == 4  # the 1 s cycles overran; the shorter ones did not
    period.record(math.nan)
    period.record(-1.0)
    assert period.cycles == 12


@pytest.mark.parametrize(
    "kwargs", [{"window": 0}, {"margin": -0.1}, {"minimum": 0.0}, {"minimum": 0.06, "initial": 0.05}]
)
def test_bad_sampling_settings(kwargs):
    with pytest.raises(ValueError):
        SamplingSettings(**kwargs)


# -- condition (12) in the controller's discrete time --------------------------


def rk4_numpy(rate, x, dt):
    k1 = rate(x)
    k2 = rate(x + 0.5 * dt * k1)
    k3 = rate(x + 0.5 * dt * k2)
    k4 = rate(x + dt * k3)
    return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def decrease_per_norm(agent: str, x: np.ndarray, dt: float, reference: tuple[float, float]) -> float:
    """(V(x+) - V(x) + δ F(x, u)) / ‖x‖² for one step of the numpy models with eq. 14 held."""
    weights, gains = TABLE_I[agent], TerminalGains()
    if agent == "leader":
        kappa, s_dot = reference
        command = leader_terminal_control(x, kappa, gains, s_dot)
        step = rk4_numpy(lambda e: leader_rate(e, command, kappa)[0], x, dt)
        u_e = leader_rate(x, command, kappa)[1]
    else:
        u_r, omega_r = reference
        command = follower_terminal_control(x, u_r, omega_r, gains)
        step = rk4_numpy(lambda e: follower_rate(e, command, u_r, omega_r)[0], x, dt)
        u_e = follower_rate(x, command, u_r, omega_r)[1]
    stage = x @ (np.array(weights.q) * x) + u_e @ (np.array(weights.r) * u_e)
    return float((0.5 * step @ step - 0.5 * x @ x + dt * stage) / (x @ x))


@pytest.mark.parametrize(
    "agent, reference", [("leader", (1.3, 0.4)), ("follower1", (1.2, 3.0)), ("follower2", (0.4, -0.5))]
)
@pytest.mark.parametrize("dt", [0.02, 0.075, 0.1])
def test_the_discrete_margin_bounds_one_step_of_the_models_and_is_reached(agent, reference, dt):
    """Against independent numpy models: no small state decreases V by less than the margin
    says, and the worst of many directions comes within 1 % of it."""
    role = "leader" if agent == "leader" else "follower"
    margin = discrete_condition_12_margin(TABLE_I[agent], TerminalGains(), dt, role, [reference])
    directions = np.random.default_rng(7).normal(size=(400, 3))
    observed = [decrease_per_norm(agent, 1e-4 * d / np.linalg.norm(d), dt, reference) for d in directions]
    assert max(observed) <= margin + 1e-6
    assert max(observed) >= margin - 0.01 * abs(margin) - 2e-5  # 400 directions, not the eigenvector


def test_the_discrete_margin_tends_to_the_continuous_one_as_the_step_shrinks():
    dt = 1e-4
    for agent in ("leader", "follower1", "follower2"):
        role = "leader" if agent == "leader" else "follower"
        discrete = discrete_condition_12_margin(TABLE_I[agent], TerminalGains(), dt, role, [(0.0, 0.0)])
        continuous = float(np.max(condition_12_margins(TABLE_I[agent], TerminalGains())))
        assert discrete / dt == pytest.approx(continuous, abs=1e-3)
