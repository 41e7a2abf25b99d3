"""Eqs. 6 and 7: omni-wheel kinematics, exact integration, gearing."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from drivers.kinematics import (
    OmniKinematics,
    WheelGearing,
    body_to_world,
    integrate_body_velocity,
    world_to_body,
)

KIN = OmniKinematics(delta=math.pi / 6, wheel_distance=0.185, wheel_radius=0.04)


def test_inverse_of_forward_is_identity():
    rng = np.random.default_rng(1)
    for body in rng.uniform(-1.0, 1.0, size=(50, 3)):
        wheels = KIN.wheel_speeds(*body)
        np.testing.assert_allclose(KIN.body_velocity(wheels), body, atol=1e-12)
    for wheels in rng.uniform(-30.0, 30.0, size=(50, 3)):
        np.testing.assert_allclose(KIN.wheel_speeds(*KIN.body_velocity(wheels)), wheels, atol=1e-10)


def test_pure_rotation_gives_lw_omega_on_every_rim():
    omega = 1.7
    rims = KIN.wheel_speeds(0.0, 0.0, omega) * KIN.wheel_radius
    np.testing.assert_allclose(rims, np.full(3, KIN.wheel_distance * omega), rtol=1e-12)


def test_eq7_rows_match_the_paper():
    c, s, lw = math.cos(KIN.delta), math.sin(KIN.delta), KIN.wheel_distance
    np.testing.assert_allclose(KIN.rim_matrix, [[c, s, lw], [-c, s, lw], [0, -1, lw]])
    # Pure forward motion: wheels 1 and 2 turn opposite, wheel 3 stands still.
    rims = KIN.wheel_speeds(0.5, 0.0, 0.0) * KIN.wheel_radius
    np.testing.assert_allclose(rims, [0.5 * c, -0.5 * c, 0.0], atol=1e-15)


def test_matrix_is_invertible_for_the_configured_delta():
    determinant = np.linalg.det(KIN.rim_matrix)
    expected = 2 * KIN.wheel_distance * math.cos(KIN.delta) * (1 + math.sin(KIN.delta))
    assert determinant == pytest.approx(expected, rel=1e-12)
    assert np.linalg.cond(KIN.rim_matrix) < 10.0


@pytest.mark.parametrize("delta", [math.pi / 2, -math.pi / 2])
def test_singular_wheel_angle_is_rejected(delta):
    with pytest.raises(ValueError, match="singular"):
        OmniKinematics(delta=delta, wheel_distance=0.2, wheel_radius=0.04)


@pytest.mark.parametrize("kwargs", [{"wheel_distance": 0.0}, {"wheel_radius": -0.01}, {"wheel_distance": math.nan}])
def test_bad_geometry_is_rejected(kwargs):
    values = {"delta": math.pi / 6, "wheel_distance": 0.2, "wheel_radius": 0.04, **kwargs}
    with pytest.raises(ValueError):
        OmniKinematics(**values)


def test_wheel_speed_constraints_are_exactly_the_wheel_limits():
    limit = 20.0
    a, b = KIN.wheel_speed_constraints(limit)
    assert a.shape == (6, 3) and b.shape == (6,)
    rng = np.random.default_rng(2)
    for body in rng.uniform([-1.5, -1.5, -8.0], [1.5, 1.5, 8.0], size=(500, 3)):
        inside = bool(np.all(a @ body <= b + 1e-12))
        assert inside == bool(np.all(np.abs(KIN.wheel_speeds(*body)) <= limit + 1e-12))


def test_eq6_round_trip():
    xdot, ydot = body_to_world(0.3, 0.5, -0.2)
    u, v = world_to_body(0.3, xdot, ydot)
    assert (float(u), float(v)) == pytest.approx((0.5, -0.2))
    xdot, ydot = body_to_world(math.pi / 2, 1.0, 0.0)
    assert (float(xdot), float(ydot)) == pytest.approx((0.0, 1.0), abs=1e-15)


@pytest.mark.parametrize("twist", [(0.4, 0.1, 0.8), (0.3, -0.2, 0.0), (0.0, 0.0, 2.0), (0.2, 0.0, 1e-12)])
def test_exact_integration_matches_many_small_steps(twist):
    u, v, omega = twist
    pose = (1.0, -2.0, 0.4)
    one_step = integrate_body_velocity(pose, u, v, omega, 2.0)
    small = pose
    for _ in range(20000):
        small = integrate_body_velocity(small, u, v, omega, 1e-4)
    np.testing.assert_allclose(one_step, small, atol=1e-9)
    # Euler integration of eq. 6 with a tiny step converges to the same pose.
    x, y, theta = pose
    dt = 1e-5
    for _ in range(200000):
        xdot, ydot = body_to_world(theta, u, v)
        x, y, theta = x + float(xdot) * dt, y + float(ydot) * dt, theta + omega * dt
    np.testing.assert_allclose(one_step, (x, y, theta), atol=2e-5)


def test_gearing_round_trips_and_signs():
    gearing = WheelGearing(gear_ratio=12.0, encoder_counts_per_turn=2000, signs=(1, -1, 1))
    wheels = np.array([1.0, 2.0, -3.0])
    rpm = gearing.motor_rpm(wheels)
    np.testing.assert_allclose(rpm, wheels * np.array([1, -1, 1]) * 12.0 * 60 / (2 * math.pi))
    np.testing.assert_allclose(gearing.wheel_speeds(rpm), wheels)
    # One wheel turn is gear_ratio × counts increments.
    np.testing.assert_allclose(gearing.wheel_angles([24000, 24000, -12000]), [2 * math.pi, -2 * math.pi, -math.pi])


@pytest.mark.parametrize(
    "kwargs",
    [
        {"gear_ratio": 0.0, "encoder_counts_per_turn": 2000},
        {"gear_ratio": 10.0, "encoder_counts_per_turn": 0},
        {"gear_ratio": 10.0, "encoder_counts_per_turn": 2000, "signs": (1, 0, 1)},
    ],
)
def test_bad_gearing_is_rejected(kwargs):
    with pytest.raises(ValueError):
        WheelGearing(**kwargs)


def test_wheel_mounts_are_90_degrees_clockwise_of_the_rolling_directions():
    """δ = 30° is wheel 1's rolling direction; it is mounted at -60°."""
    mounts = KIN.wheel_mounts()
    assert [(m.wheel, m.position_deg, m.rolling_deg) for m in mounts] == [
        (1, -60.0, 30.0),
        (2, 60.0, 150.0),
        (3, 180.0, -90.0),
    ]
    for mount, row in zip(mounts, KIN.rim_matrix, strict=True):
        at = KIN.wheel_distance * np.array(
            [math.cos(math.radians(mount.position_deg)), math.sin(math.radians(mount.position_deg))]
        )
        rolling = np.array([math.cos(math.radians(mount.rolling_deg)), math.sin(math.radians(mount.rolling_deg))])
        # Eq. 7's row is the velocity of the robot at the wheel's contact point along its rolling
        # direction: for a turn ω about the centre, that velocity is ω × at = ω (-at_y, at_x).
        np.testing.assert_allclose(row[:2], rolling, atol=1e-12)
        assert rolling @ np.array([-at[1], at[0]]) == pytest.approx(row[2], rel=1e-12)


def test_the_wheel_geometry_page_agrees_with_eq_7():
    """docs/wheel-geometry.md's table is what wheel_mounts() reads off eq. 7."""
    page = (Path(__file__).resolve().parent.parent / "docs" / "wheel-geometry.md").read_text()
    rows = [line for line in page.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert len(rows) == 3
    for row, mount in zip(rows, KIN.wheel_mounts(), strict=True):
        cells = [cell.strip() for cell in row.strip("|").split("|")]
        assert int(cells[0]) == mount.wheel
        assert cells[2].startswith(f"{mount.position_deg:+.0f}°".replace("+180", "180"))
        assert cells[3].startswith(f"{mount.rolling_deg:+.0f}°")
