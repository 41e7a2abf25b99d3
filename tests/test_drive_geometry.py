"""drivers.drive_geometry: odometry against the camera, move by move."""

from __future__ import annotations

import math

import pytest

from drivers.drive_geometry import GeometryReport, Move, body_displacement, check_moves

GOOD = [
    Move("+x", (0.300, 0.000, 0.000), (0.302, -0.004, -0.002)),
    Move("+y", (-0.001, 0.301, 0.000), (0.000, 0.297, 0.003)),
    Move("+ω", (0.000, 0.000, 0.754), (0.002, -0.003, 0.751)),
]


def seen_as(turn: float = 0.0, mirror: bool = False, scale: float = 1.0, spin: float = 1.0) -> list[Move]:
    """The good moves as a robot built otherwise shows them to the camera."""
    moves = []
    for move in GOOD:
        x, y, theta = move.odometry
        if mirror:
            y, theta = -y, -theta
        c, s = math.cos(turn), math.sin(turn)
        moves.append(Move(move.name, move.odometry, (scale * (c * x - s * y), scale * (s * x + c * y), spin * theta)))
    return moves


def test_a_robot_built_as_eq_7_says_passes():
    assert check_moves(GOOD) == GeometryReport((), pytest.approx(0.0, abs=1.0))


def test_a_drive_frame_turned_by_90_degrees_is_named_with_its_angle():
    report = check_moves(seen_as(turn=math.pi / 2))
    assert report.drive_frame_turn_deg == pytest.approx(90.0, abs=0.5)
    assert [p.split(":")[0] for p in report.problems] == ["commanded +x", "commanded +y"]
    assert all(p.endswith("+90° off") for p in report.problems)


def test_a_mirrored_robot_and_a_reversed_turn_are_caught():
    mirrored = check_moves(seen_as(mirror=True))
    assert any(p.startswith("commanded +y") and "180° off" in p for p in mirrored.problems)
    assert any(p.startswith("commanded +ω") and "the wrong way" in p for p in mirrored.problems)
    assert not any(p.startswith("commanded +x") for p in mirrored.problems)


def test_a_wrong_wheel_radius_shows_as_a_distance_and_a_turn_off():
    report = check_moves(seen_as(scale=0.6, spin=0.6))
    assert any("0.60 × the distance" in p for p in report.problems)
    assert any("0.60 × the turn" in p for p in report.problems)


def test_spurious_motion_and_no_motion_are_findings():
    drifting = [Move("+x", (0.3, 0.0, 0.0), (0.3, 0.0, 0.3)), Move("+ω", (0.0, 0.0, 0.75), (0.1, 0.0, 0.75))]
    problems = check_moves(drifting).problems
    assert any("turned as well" in p for p in problems) and any("the centre moved" in p for p in problems)
    assert "no motion to compare" in check_moves([Move("+y", (0.0, 0.0, 0.0), (0.0, 0.3, 0.0))]).problems[0]


def test_body_displacement_is_in_the_start_frame():
    dx, dy, dtheta = body_displacement((1.0, 2.0, math.pi / 2), (1.0, 2.3, math.pi / 2 + 0.1))
    assert (dx, dy, dtheta) == (pytest.approx(0.3), pytest.approx(0.0, abs=1e-12), pytest.approx(0.1))
    assert body_displacement((0.0, 0.0, 3.1), (0.0, 0.0, -3.1))[2] == pytest.approx(2 * math.pi - 6.2)
