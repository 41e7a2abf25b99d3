"""Eqs. 4-5: the follower's reference, proved against finite differences of its own positions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from comms.messages import SCHEMA_VERSION, LeaderPlan
from robot_agent.config.formation_file import BUILTIN_FORMATIONS, read_formation_file
from robot_agent.formation.reference import leader_motion
from robot_agent.geometry import LEADER, Formation, Path, _kernels, follower_reference
from robot_agent.geometry.follower_reference import follower_reference_along
from robot_agent.geometry.formation import ScheduleEntry, Shape

U_C = 0.4  # m/s, the paper's u_o


def finite_difference_motion(path, formation, follower, s_c, ds):
    """Speed, direction of motion and turn rate of the reference *positions* at s_c (time = s_c / u_c)."""
    samples = np.concatenate([s_c[:1] - 2 * ds, s_c[:1] - ds, s_c, s_c[-1:] + ds, s_c[-1:] + 2 * ds])
    ref = follower_reference(path, formation, follower, samples, U_C)
    xy = np.column_stack([ref.x, ref.y])
    dt = ds / U_C
    velocity = (xy[2:] - xy[:-2]) / (2 * dt)  # at samples[1:-1]
    direction = np.unwrap(np.arctan2(velocity[:, 1], velocity[:, 0]))
    turn_rate = (direction[2:] - direction[:-2]) / (2 * dt)  # at samples[2:-2] == s_c
    speed = np.hypot(velocity[1:-1, 0], velocity[1:-1, 1])
    return speed, direction[1:-1], turn_rate


def assert_close(measured, predicted, what):
    """Within 1e-3 relative, or 1e-4 absolute near zero."""
    error = np.abs(measured - predicted)
    bound = np.maximum(1e-3 * np.abs(predicted), 1e-4)
    worst = int(np.argmax(error / bound))
    assert np.all(error <= bound), f"{what}: error {error[worst]:.3g} > {bound[worst]:.3g} at sample {worst}"


@pytest.mark.parametrize("follower", [1, 2])
def test_eqs_4_5_agree_with_finite_differences_along_the_whole_paper_schedule(lemniscate, paper, follower):
    """s_c from 0 to 22 m: both transitions and the lemniscate's four inflection points.

    The step is small (20 µm) because at each end of a quintic window the third derivative of q
    jumps, so the turn rate has a kink there, where a central difference is only first-order.
    """
    ds = 2e-5
    inflections = [lemniscate.length * (0.25 + 0.5 * n) for n in range(4)]
    assert max(inflections) < 22.0
    for chunk_start in np.arange(0.0, 22.0, 1.0):
        s_c = np.arange(chunk_start, chunk_start + 1.0, ds)
        ref = follower_reference(lemniscate, paper, follower, s_c, U_C)
        speed, direction, turn_rate = finite_difference_motion(lemniscate, paper, follower, s_c, ds)
        assert_close(speed, ref.u, "speed u_i (eq. 4)")
        heading_error = np.angle(np.exp(1j * (direction - ref.theta)))
        assert np.all(np.abs(heading_error) <= 1e-4), "direction of motion θ_i"
        assert_close(turn_rate, ref.omega, "turn rate ω_i (eq. 5)")


def test_reference_position_is_the_offset_point(lemniscate, paper):
    s_c = 3.0
    ref = follower_reference(lemniscate, paper, 1, s_c, U_C)
    sigma = s_c - 0.7
    expected = lemniscate.point(sigma) + 0.5 * lemniscate.normal(sigma)
    assert (ref.x, ref.y) == pytest.approx(tuple(expected), abs=1e-12)
    assert ref.s == pytest.approx(sigma)
    assert (ref.p, ref.q) == pytest.approx((-0.7, 0.5))


def test_leader_reference_is_the_point_c(lemniscate, paper):
    s_c = np.linspace(0.0, 20.0, 50)
    ref = follower_reference(lemniscate, paper, LEADER, s_c, U_C)
    np.testing.assert_allclose(np.column_stack([ref.x, ref.y]), lemniscate.point(s_c), atol=1e-12)
    np.testing.assert_allclose(ref.u, U_C)
    np.testing.assert_allclose(ref.omega, lemniscate.curvature(s_c) * U_C, atol=1e-12)


@pytest.mark.parametrize("q", [0.5, -0.5])
def test_constant_offset_on_a_circle_is_exact(q):
    """On a circle of radius R (counter-clockwise), the offset circle has radius R - q."""
    radius = 2.0
    path = Path.circle(radius)
    formation = Formation("c", {"only": Shape("only", {1: (-0.3, q)})}, [ScheduleEntry("only")])
    ref = follower_reference(path, formation, 1, np.linspace(0.0, 20.0, 40), U_C)
    np.testing.assert_allclose(ref.u, U_C * (radius - q) / radius, rtol=1e-9)
    np.testing.assert_allclose(ref.kappa, 1.0 / (radius - q), rtol=1e-9)
    np.testing.assert_allclose(ref.omega, U_C / radius, rtol=1e-9)


def test_p_transition_changes_the_speed_by_one_plus_dp(paper):
    """On a straight line, u_i = u_c (1 + dp/ds_c) exactly."""
    line = Path.from_waypoints([[0.0, 0.0], [50.0, 0.0]], closed=False)
    for s_c in (6.5, 6.95, 7.4):
        ref = follower_reference(line, paper, 2, s_c, U_C)
        dp = float(paper.offset(2, s_c).dp)
        assert ref.u == pytest.approx(U_C * (1.0 + dp), rel=1e-9)
        assert ref.omega == pytest.approx(0.0, abs=1e-12)


def test_scalars_give_floats_and_arrays_give_arrays(lemniscate, paper):
    ref = follower_reference(lemniscate, paper, 2, 1.0, U_C)
    assert all(isinstance(getattr(ref, name), float) for name in ("s", "x", "y", "theta", "u", "omega", "kappa"))
    horizon = follower_reference(lemniscate, paper, 2, np.linspace(1.0, 2.0, 20), np.full(20, U_C))
    assert horizon.x.shape == (20,) and horizon.omega.shape == (20,)
    assert -math.pi < horizon.theta.min() and horizon.theta.max() <= math.pi


@pytest.mark.parametrize("name", ["paper", "ten"])
def test_the_compiled_horizon_is_numpys_arithmetic(lemniscate, name):
    """The control loop computes a follower's horizon in C (robot_agent/geometry/_kernels.c),
    where numpy's sixty calls took most of a millisecond after the loop's sleep: the same numbers
    to rounding, across the ramps of the formation, the closed path's wrap and, on an open path,
    beyond its ends, and the leader's own reference (robot 0) as the point C."""
    formation = read_formation_file(BUILTIN_FORMATIONS[name])
    open_path = Path.from_waypoints([(0.0, 0.0), (2.0, 0.5), (4.0, -0.5), (6.0, 0.0)], closed=False)
    rng = np.random.default_rng(3)
    for path in (lemniscate, open_path):
        beyond = 2.0 if not path.closed else 0.0
        for follower in (LEADER, *formation.followers):
            s_c = np.sort(rng.uniform(-beyond, formation.schedule_end + path.length + beyond, 400))
            u_c = rng.uniform(0.0, 0.8, s_c.size)
            expected = follower_reference(path, formation, follower, s_c, u_c)
            compiled, finite = follower_reference_along(path, formation, follower, s_c, u_c)
            assert finite
            for field in ("s", "x", "y", "theta", "u", "omega", "kappa", "p", "q"):
                np.testing.assert_allclose(getattr(compiled, field), getattr(expected, field), rtol=0, atol=1e-12)


def test_the_compiled_leader_motion_is_numpys():
    rates = np.array([0.1, 0.4, 0.0, 0.35, 0.8])
    plan = LeaderPlan(
        version=SCHEMA_VERSION, fleet="lab", sender=0, incarnation=1, seq=1, stamp=10.0, s=3.25,
        s_dot=list(rates), dt=0.05, pose=(0.0, 0.0, 0.0), formation_version=1,
    )  # fmt: skip
    for now, step in ((9.9, 0.01), (10.0, 0.05), (10.013, 0.02), (10.3, 0.1), (10.4, -0.02)):
        times = now + step * np.arange(21)
        expected = leader_motion(plan, times)
        s_c, s_dot = np.empty(21), np.empty(21)
        _kernels.leader_motion(now, step, plan.stamp, plan.s, plan.dt, rates, s_c, s_dot)
        np.testing.assert_array_equal(s_c, expected.s)
        np.testing.assert_array_equal(s_dot, expected.s_dot)
    with pytest.raises(ValueError, match="out_rates"):
        _kernels.leader_motion(10.0, 0.02, 10.0, 0.0, 0.05, rates, np.empty(3), np.empty(4))


def test_a_horizon_of_nan_is_not_finite(lemniscate, paper):
    s_c = np.array([1.0, np.nan, 2.0])
    reference, finite = follower_reference_along(lemniscate, paper, 1, s_c, np.full(3, 0.4))
    assert not finite and np.isnan(reference.x[1])
    with pytest.raises(ValueError, match="one-dimensional"):
        follower_reference_along(lemniscate, paper, 1, np.zeros((2, 2)), np.zeros((2, 2)))
