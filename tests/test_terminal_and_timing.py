"""Condition (12) for Table I with eq. 14's gains, checked on the nonlinear error models; δ_k."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot_agent.control import TABLE_I, TerminalGains
from robot_agent.control.terminal import condition_12_margins, follower_terminal_control, leader_terminal_control
from robot_agent.timing import SamplingPeriod, SamplingSettings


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
