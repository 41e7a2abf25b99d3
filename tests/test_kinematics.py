"""Eqs. 6 and 7: omni-wheel kinematics, exact integration, gearing."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from drivers.kinematics import (
    OmniKinematics,
    Wheel,
    WheelGearing,
    body_to_world,
    cos_sin_degrees,
    integrate_body_velocity,
    paper_layout,
    world_to_body,
)

L_W, RADIUS = 0.185, 0.04
KIN = paper_layout(30.0, L_W, RADIUS)
# The common four-wheel layouts (docs/wheel-geometry.md): wheels at the corners of a square (X)
# or on the axes (+), each axle pointing at the centre, rolling 90° counter-clockwise of its place.
FOUR_X = OmniKinematics(tuple(Wheel(angle, 0.2, angle + 90.0, 0.05) for angle in (45.0, 135.0, -135.0, -45.0)))
FOUR_PLUS = OmniKinematics(tuple(Wheel(angle, 0.2, angle + 90.0, 0.05) for angle in (0.0, 90.0, 180.0, -90.0)))


def test_inverse_of_forward_is_identity():
    rng = np.random.default_rng(1)
    for kinematics in (KIN, FOUR_X, FOUR_PLUS):
        for body in rng.uniform(-1.0, 1.0, size=(50, 3)):
            wheels = kinematics.wheel_speeds(*body)
            np.testing.assert_allclose(kinematics.body_velocity(wheels), body, atol=1e-12)
    for wheels in rng.uniform(-30.0, 30.0, size=(50, 3)):
        np.testing.assert_allclose(KIN.wheel_speeds(*KIN.body_velocity(wheels)), wheels, atol=1e-10)


def test_pure_rotation_gives_lw_omega_on_every_rim():
    omega = 1.7
    rims = KIN.wheel_speeds(0.0, 0.0, omega) * RADIUS
    np.testing.assert_allclose(rims, np.full(3, L_W * omega), rtol=1e-12)
    np.testing.assert_allclose(FOUR_X.wheel_speeds(0.0, 0.0, omega) * 0.05, np.full(4, 0.2 * omega), rtol=1e-12)


def test_the_paper_layout_is_eq_7_to_the_last_bit():
    """The default layout's matrix is the paper's formula itself, not a close approximation:
    the paper's figures do not move when the wheels become data."""
    for delta_deg in (30.0, 25.0, -10.0):
        delta = math.radians(delta_deg)
        c, s = math.cos(delta), math.sin(delta)
        paper = np.array([[c, s, L_W], [-c, s, L_W], [0.0, -1.0, L_W]])
        layout = paper_layout(delta_deg, L_W, RADIUS)
        assert np.array_equal(layout.rim_matrix, paper), (delta_deg, layout.rim_matrix - paper)
        assert np.array_equal(layout.wheel_matrix, paper / RADIUS)
    # Pure forward motion: wheels 1 and 2 turn opposite, wheel 3 stands still.
    rims = KIN.wheel_speeds(0.5, 0.0, 0.0) * RADIUS
    c = math.cos(math.radians(30.0))
    np.testing.assert_allclose(rims, [0.5 * c, -0.5 * c, 0.0], atol=1e-15)


def test_a_wheel_placed_by_x_and_y_has_the_row_of_its_contact_point_velocity():
    """Eq. 7's row of any wheel: the velocity of its contact point, (u - ω y, v + ω x), along its
    rolling direction."""
    rng = np.random.default_rng(4)
    for x, y, rolling in rng.uniform([-0.3, -0.3, -180.0], [0.3, 0.3, 180.0], size=(30, 3)):
        wheel = Wheel.at(x, y, rolling, 0.05)
        np.testing.assert_allclose(wheel.position, (x, y), atol=1e-15)
        u, v, omega = rng.uniform(-1.0, 1.0, 3)
        direction = np.array([math.cos(math.radians(rolling)), math.sin(math.radians(rolling))])
        expected = direction @ np.array([u - omega * y, v + omega * x])
        assert np.dot(wheel.rim_row, (u, v, omega)) == pytest.approx(expected, abs=1e-14)


def test_degrees_are_exact_where_eq_7_needs_them():
    assert cos_sin_degrees(90.0) == (0.0, 1.0) and cos_sin_degrees(-90.0) == (0.0, -1.0)
    assert cos_sin_degrees(180.0) == (-1.0, 0.0) and cos_sin_degrees(-270.0) == (0.0, 1.0)
    c30, s30 = cos_sin_degrees(30.0)
    assert cos_sin_degrees(150.0) == (-c30, s30) and cos_sin_degrees(-30.0) == (c30, -s30)
    for angle in np.random.default_rng(5).uniform(-720.0, 720.0, 200):
        c, s = cos_sin_degrees(float(angle))
        assert (c, s) == pytest.approx((math.cos(math.radians(angle)), math.sin(math.radians(angle))), abs=1e-14)


def test_matrix_is_invertible_for_the_configured_delta():
    determinant = np.linalg.det(KIN.rim_matrix)
    delta = math.radians(30.0)
    expected = 2 * L_W * math.cos(delta) * (1 + math.sin(delta))
    assert determinant == pytest.approx(expected, rel=1e-12)
    assert np.linalg.cond(KIN.rim_matrix) < 10.0


@pytest.mark.parametrize("delta_deg", [90.0, -90.0])
def test_singular_wheel_angle_is_rejected(delta_deg):
    with pytest.raises(ValueError, match="cannot produce every body motion"):
        paper_layout(delta_deg, 0.2, 0.04)


@pytest.mark.parametrize(
    "wheels, motion",
    [
        # Every wheel rolls straight out from the centre: none can turn the robot.
        ([Wheel(angle, 0.2, angle, 0.05) for angle in (0.0, 120.0, -120.0)], "∝ (+0.00, +0.00, +1.00)"),
        # All four roll forward (a tank on omni wheels): nothing drives it sideways.
        (
            [Wheel.at(x, y, 0.0, 0.05) for x, y in ((0.2, 0.2), (-0.2, 0.2), (-0.2, -0.2), (0.2, -0.2))],
            "∝ (+0.00, +1.00, +0.00)",
        ),
        ([Wheel(0.0, 0.0, angle, 0.05) for angle in (0.0, 120.0, -120.0)], "at the centre"),
    ],
)
def test_a_layout_that_cannot_produce_every_motion_is_refused_in_one_line(wheels, motion):
    with pytest.raises(ValueError) as error:
        OmniKinematics(tuple(wheels))
    message = str(error.value)
    assert "\n" not in message and motion in message, message


def test_two_wheels_are_no_omnidirectional_robot():
    with pytest.raises(ValueError, match="at least three wheels"):
        OmniKinematics((Wheel(0.0, 0.2, 90.0, 0.05), Wheel(180.0, 0.2, 270.0, 0.05)))


@pytest.mark.parametrize(
    "kwargs", [{"distance": -0.1}, {"radius": 0.0}, {"distance": math.nan}, {"rolling_deg": math.inf}]
)
def test_bad_wheel_geometry_is_rejected(kwargs):
    values = {"angle_deg": 0.0, "distance": 0.2, "rolling_deg": 90.0, "radius": 0.04, **kwargs}
    with pytest.raises(ValueError):
        Wheel(**values)


def test_the_four_wheel_layouts_drive_each_wheel_as_the_drawing_says():
    """X: forward turns the two front wheels one way and the two rear ones the other, each at
    cos 45°; +: forward turns only the wheels on the y axis."""
    rims = FOUR_X.wheel_speeds(1.0, 0.0, 0.0) * 0.05
    k = math.cos(math.radians(45.0))
    np.testing.assert_allclose(rims, [-k, -k, k, k], atol=1e-15)
    rims = FOUR_PLUS.wheel_speeds(1.0, 0.0, 0.0) * 0.05
    np.testing.assert_allclose(rims, [0.0, -1.0, 0.0, 1.0], atol=1e-15)


def test_more_than_three_wheels_report_what_no_rigid_motion_explains():
    """A consistent set of wheel turns fits with no residual; one wheel slipping (turning less
    than the others say it should) leaves a residual the size of its slip, at the rim."""
    body = np.array([0.3, -0.1, 0.5])
    consistent = FOUR_X.wheel_speeds(*body)
    fit = FOUR_X.fit(consistent)
    np.testing.assert_allclose(fit.body, body, atol=1e-12)
    assert fit.residual == pytest.approx(0.0, abs=1e-12)
    slipping = consistent.copy()
    slipping[2] -= 0.02 / 0.05  # wheel 3 short by 2 cm at its rim
    fit = FOUR_X.fit(slipping)
    # Four wheels, one redundant direction: the residual of an error e on one wheel is its
    # projection on that direction, (1, -1, 1, -1) / 2 for the X layout: |e| / 4 on each
    # wheel, whose root mean square is 5 mm.
    assert fit.residual == pytest.approx(0.005, rel=1e-9)
    assert KIN.fit(KIN.wheel_speeds(*body)).residual == 0.0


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
    gearing = WheelGearing.uniform(12.0, 2000, signs=(1, -1, 1))
    wheels = np.array([1.0, 2.0, -3.0])
    rpm = gearing.motor_rpm(wheels)
    np.testing.assert_allclose(rpm, wheels * np.array([1, -1, 1]) * 12.0 * 60 / (2 * math.pi))
    np.testing.assert_allclose(gearing.wheel_speeds(rpm), wheels)
    # The same arithmetic, in the same order, as the one-gear formula: the same bits.
    assert np.array_equal(rpm, wheels * np.array([1.0, -1.0, 1.0]) * 12.0 * 60.0 / (2.0 * math.pi))
    assert gearing.motor_rpm_of([1.0, 2.0, -3.0]) == rpm.tolist()  # the drives' per-cycle floats
    counts = np.array([12345.0, -2345.0, 7.0])
    assert np.array_equal(gearing.wheel_angles(counts), counts / (2000 * 12.0) * np.array([1, -1, 1]) * 2.0 * math.pi)
    # One wheel turn is gear_ratio × counts increments.
    np.testing.assert_allclose(gearing.wheel_angles([24000, 24000, -12000]), [2 * math.pi, -2 * math.pi, -math.pi])


def test_each_wheel_has_its_own_gear_and_encoder():
    gearing = WheelGearing((12.0, 12.0, 19.0, 12.0), (2000, 2000, 4096, 1024), (1, 1, -1, 1))
    turn = 2 * math.pi
    np.testing.assert_allclose(gearing.wheel_angles([24000, 24000, -19 * 4096, 12 * 1024]), [turn] * 4)
    np.testing.assert_allclose(gearing.motor_rpm([turn] * 4), [720.0, 720.0, -1140.0, 720.0])


@pytest.mark.parametrize("kinematics", [KIN, FOUR_X, FOUR_PLUS], ids=["paper", "four-x", "four-plus"])
def test_the_float_conversions_are_the_array_ones(kinematics):
    # The simulated body and the odometry run eq. 7 inverted and the gearing in floats (once a
    # cycle, where numpy's calls cost more than the arithmetic): the same numbers as the arrays'.
    rng = np.random.default_rng(3)
    n = kinematics.count
    gearing = WheelGearing(tuple(rng.uniform(5.0, 30.0, n)), tuple(int(c) for c in rng.integers(500, 5000, n)),
                           tuple(int(s) for s in rng.choice([-1, 1], n)))  # fmt: skip
    for _ in range(20):
        speeds = rng.normal(0.0, 10.0, n)
        np.testing.assert_allclose(kinematics.body_velocity_of(speeds.tolist()), kinematics.body_velocity(speeds),
                                   rtol=1e-12, atol=1e-12)  # fmt: skip
        counts = rng.normal(0.0, 1e6, n)
        assert gearing.wheel_angles_of(counts.tolist()) == gearing.wheel_angles(counts).tolist()
    with pytest.raises(ValueError, match=f"expected {n} wheel speeds"):
        kinematics.body_velocity_of([0.0] * (n + 1))


@pytest.mark.parametrize(
    "args",
    [
        ((0.0, 12.0, 12.0), (2000,) * 3, (1, 1, 1)),
        ((12.0,) * 3, (2000, 0, 2000), (1, 1, 1)),
        ((12.0,) * 3, (2000,) * 3, (1, 0, 1)),
        ((12.0,) * 4, (2000,) * 3, (1, 1, 1, 1)),
        ((12.0,) * 2, (2000,) * 2, (1, 1)),
    ],
)
def test_bad_gearing_is_rejected(args):
    with pytest.raises(ValueError):
        WheelGearing(*args)


def test_wheel_mounts_are_90_degrees_clockwise_of_the_rolling_directions():
    """δ = 30° is wheel 1's rolling direction; it is mounted at -60°."""
    mounts = KIN.wheel_mounts()
    assert [(m.wheel, m.position_deg, m.rolling_deg) for m in mounts] == [
        (1, -60.0, 30.0),
        (2, 60.0, 150.0),
        (3, 180.0, -90.0),
    ]
    for mount, row in zip(mounts, KIN.rim_matrix, strict=True):
        at = L_W * np.array([math.cos(math.radians(mount.position_deg)), math.sin(math.radians(mount.position_deg))])
        rolling = np.array([math.cos(math.radians(mount.rolling_deg)), math.sin(math.radians(mount.rolling_deg))])
        # Eq. 7's row is the velocity of the robot at the wheel's contact point along its rolling
        # direction: for a turn ω about the centre, that velocity is ω × at = ω (-at_y, at_x).
        np.testing.assert_allclose(row[:2], rolling, atol=1e-12)
        assert rolling @ np.array([-at[1], at[0]]) == pytest.approx(row[2], rel=1e-12)


def test_the_wheel_geometry_page_agrees_with_eq_7():
    """docs/wheel-geometry.md's tables (the paper's layout, the four-wheel X and +) are what
    wheel_mounts() reads off each layout, and the + layout's forward motion turns wheels 2 and 4."""
    page = (Path(__file__).resolve().parent.parent / "docs" / "wheel-geometry.md").read_text()
    tables: dict[str, list[str]] = {}
    name = None
    for line in page.splitlines():
        if line.startswith("| ") and "CANopen node" in line:
            name = line.split("|")[1].strip()
            tables[name] = []
        elif name is not None and line.startswith("| ") and line[2].isdigit():
            tables[name].append(line)
        elif not line.startswith("|"):
            name = None
    assert set(tables) == {"wheel", "X wheel", "+ wheel"}, tables

    def degrees(value: float) -> str:
        return {"+180°": "180°", "+0°": "0°"}.get(f"{value:+.0f}°", f"{value:+.0f}°")

    for table, layout in (("wheel", KIN), ("X wheel", FOUR_X), ("+ wheel", FOUR_PLUS)):
        rows = tables[table]
        assert len(rows) == layout.count, (table, rows)
        for row, mount in zip(rows, layout.wheel_mounts(), strict=True):
            cells = [cell.strip() for cell in row.strip("|").split("|")]
            assert int(cells[0]) == mount.wheel
            assert cells[2].startswith(degrees(mount.position_deg)), cells
            assert cells[3].startswith(degrees(mount.rolling_deg)), cells
    assert list(FOUR_PLUS.wheel_speeds(1.0, 0.0, 0.0) != 0.0) == [False, True, False, True]
