"""Paths parameterized by arc length: accuracy against the exact lemniscate, splines, projection."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from robot_agent.config.path_file import read_path_file
from robot_agent.config.toml_reader import ConfigError
from robot_agent.geometry import Path

A = 2.3


def exact_speed(t: float) -> float:
    """|r'(t)| of eq. 16."""
    return A / math.sqrt(1.0 + math.sin(t) ** 2)


def exact_arc_length(t: float) -> float:
    return quad(exact_speed, 0.0, t, epsabs=1e-13, epsrel=1e-13, limit=200)[0]


def exact_point(t: float) -> tuple[float, float]:
    d = 1.0 + math.sin(t) ** 2
    return A * math.cos(t) / d, A * math.sin(t) * math.cos(t) / d


def exact_curvature(t: float) -> float:
    """Signed curvature of Bernoulli's lemniscate: 3 r / a², positive on the right lobe (x > 0)."""
    x, y = exact_point(t)
    return math.copysign(3.0 * math.hypot(x, y) / A**2, x)


def test_lemniscate_length(lemniscate):
    assert lemniscate.length == pytest.approx(12.061, abs=5e-4)
    assert lemniscate.length == pytest.approx(exact_arc_length(2 * math.pi), abs=1e-9)
    assert lemniscate.closed


def test_position_and_curvature_at_the_same_arc_length(lemniscate):
    """Position within 1e-4 m; curvature within 1e-3 relative where |k| > 0.05 1/m."""
    worst_position = worst_curvature = 0.0
    for s in np.linspace(0.0, lemniscate.length, 301)[:-1]:
        t = brentq(lambda t, s=s: exact_arc_length(t) - s, 0.0, 2 * math.pi, xtol=1e-14)
        x, y = exact_point(t)
        worst_position = max(worst_position, float(np.hypot(*(lemniscate.point(s) - (x, y)))))
        k = exact_curvature(t)
        if abs(k) > 0.05:
            worst_curvature = max(worst_curvature, abs(float(lemniscate.curvature(s)) - k) / abs(k))
    assert worst_position < 1e-4
    assert worst_curvature < 1e-3
    # What the representation actually achieves (documented in path.py): far below the demand.
    assert worst_position < 1e-9 and worst_curvature < 1e-6


def test_heading_and_curvature_derivative_are_consistent(lemniscate):
    s = np.linspace(0.0, 2 * lemniscate.length, 4001)
    step = 1e-5
    d_heading = np.angle(np.exp(1j * (lemniscate.heading(s + step) - lemniscate.heading(s - step)))) / (2 * step)
    np.testing.assert_allclose(d_heading, lemniscate.curvature(s), atol=1e-7)
    d_kappa = (lemniscate.curvature(s + step) - lemniscate.curvature(s - step)) / (2 * step)
    np.testing.assert_allclose(d_kappa, lemniscate.curvature_derivative(s), atol=1e-6)
    tangent = (lemniscate.point(s + step) - lemniscate.point(s - step)) / (2 * step)
    np.testing.assert_allclose(tangent, lemniscate.tangent(s), atol=1e-8)


def test_start_and_tightest_radius(lemniscate):
    np.testing.assert_allclose(lemniscate.point(0.0), [A, 0.0], atol=1e-12)
    assert float(lemniscate.heading(0.0)) == pytest.approx(math.pi / 2)
    assert float(lemniscate.curvature(0.0)) == pytest.approx(3 / A, rel=1e-9)
    k = lemniscate.sample(0.001).kappa
    assert 1 / np.max(np.abs(k)) == pytest.approx(A / 3, rel=1e-6)  # 0.767 m


def test_closed_path_wraps_cumulative_arc_length(lemniscate):
    s = np.array([0.3, 5.0, 11.9])
    for laps in (1, 2, -1):
        shifted = s + laps * lemniscate.length
        np.testing.assert_allclose(lemniscate.point(shifted), lemniscate.point(s), atol=1e-9)
        np.testing.assert_allclose(lemniscate.curvature(shifted), lemniscate.curvature(s), atol=1e-9)


def test_scalar_and_array_shapes(lemniscate):
    assert lemniscate.point(1.0).shape == (2,)
    assert lemniscate.point(np.zeros((4, 3))).shape == (4, 3, 2)
    assert np.ndim(lemniscate.heading(1.0)) == 0
    assert lemniscate.curvature(np.zeros(7)).shape == (7,)


def test_circle_is_exact():
    path = Path.circle(1.5, center=(1.0, 2.0))
    assert path.length == pytest.approx(2 * math.pi * 1.5, rel=1e-12)
    s = np.linspace(0.0, path.length, 50)
    np.testing.assert_allclose(path.curvature(s), 1 / 1.5, rtol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(path.point(s) - (1.0, 2.0), axis=-1), 1.5, atol=1e-12)


def test_closed_waypoint_spline_is_c2_and_close_to_its_circle():
    angles = np.linspace(0.0, 2 * math.pi, 24, endpoint=False)
    points = np.column_stack([2.0 * np.cos(angles), 2.0 * np.sin(angles)])
    path = Path.from_waypoints(points, closed=True)
    assert path.length == pytest.approx(4 * math.pi, rel=1e-4)
    s = np.linspace(0.0, path.length, 2000)
    # A chord-length cubic through 24 points of a circle bends within 0.6 % of it.
    np.testing.assert_allclose(path.curvature(s), 0.5, rtol=1e-2)
    # C2: position, heading and curvature continuous across the waypoints (and the seam).
    knots = [path.project(p).s for p in points[:5]] + [path.length]
    for knot in knots:
        before, after = knot - 1e-7, knot + 1e-7
        assert float(np.hypot(*(path.point(before) - path.point(after)))) < 1e-6
        assert float(path.curvature(before)) == pytest.approx(float(path.curvature(after)), abs=1e-5)


def test_open_path_is_extended_straight_beyond_its_ends():
    path = Path.from_waypoints([[0.0, 0.0], [1.0, 0.5], [2.0, 0.0]], closed=False)
    assert not path.closed
    for s, end in ((-0.5, 0.0), (path.length + 0.5, path.length)):
        direction = path.tangent(end)
        expected = path.point(end) + (s - end) * direction
        np.testing.assert_allclose(path.point(s), expected, atol=1e-12)
        assert float(path.curvature(s)) == 0.0
    np.testing.assert_allclose(path.point(0.0), [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(path.point(path.length), [2.0, 0.0], atol=1e-12)


@pytest.mark.parametrize(
    "points, closed, message",
    [
        ([[0, 0], [1, 1]], True, "at least 3"),
        ([[0, 0]], False, "at least 2"),
        ([[0, 0], [0, 0], [1, 0]], False, "coincide"),
        ([[0, 0], [math.nan, 1], [1, 0]], False, "finite"),
    ],
)
def test_bad_waypoints_are_rejected(points, closed, message):
    with pytest.raises(ValueError, match=message):
        Path.from_waypoints(points, closed=closed)


def test_local_projection_never_jumps_branches_at_the_crossing(lemniscate):
    """A robot 4 cm left of the path, driving two laps through the figure-8 crossing."""
    s_true = np.linspace(0.0, 2 * lemniscate.length, 1200)
    points = lemniscate.point(s_true) + 0.04 * lemniscate.normal(s_true)
    s_estimate = 0.0
    for s, point in zip(s_true, points, strict=True):
        projection = lemniscate.project(point, s_guess=s_estimate, window=0.5)
        assert projection.s == pytest.approx(s, abs=1e-6)
        assert projection.lateral == pytest.approx(0.04, abs=1e-6)
        s_estimate = projection.s
    assert s_estimate > lemniscate.length  # cumulative over laps


def test_global_projection_finds_the_nearest_point(lemniscate):
    projection = lemniscate.project([A + 0.3, 0.0])
    assert projection.s % lemniscate.length == pytest.approx(0.0, abs=1e-6) or projection.s == pytest.approx(
        lemniscate.length, abs=1e-6
    )
    assert projection.lateral == pytest.approx(-0.3, abs=1e-9)  # right of a path heading +y
    assert projection.distance == pytest.approx(0.3, abs=1e-9)


def test_csv_waypoint_file(tmp_path):
    file = tmp_path / "track.csv"
    file.write_text("x,y\n# a square, closed by repeating the first point\n0,0\n2,0\n2,2\n0,2\n0,0\n")
    path = read_path_file(file)
    assert path.closed
    assert path.length == pytest.approx(8.0, rel=0.15)
    file.write_text("0,0\n1,0\n2,1\n")
    assert not read_path_file(file).closed


def test_toml_path_files(tmp_path):
    file = tmp_path / "path.toml"
    file.write_text('curve = "waypoints"\nclosed = false\npoints = [[0, 0], [1, 0], [2, 1]]\n')
    assert not read_path_file(file).closed
    file.write_text('curve = "lemniscate"\na = 2.3\n')
    assert read_path_file(file).length == pytest.approx(12.061, abs=5e-4)
    file.write_text('curve = "ellipse"\na = 2.0\nb = 1.0\n')
    assert read_path_file(file).length == pytest.approx(9.688448, rel=1e-6)


@pytest.mark.parametrize(
    "text, key, message",
    [
        ('curve = "spiral"\n', "curve", "unknown value"),
        ('curve = "circle"\nradius = -1.0\n', "radius", "must be > 0"),
        ('curve = "circle"\nradius = nan\n', "radius", "finite"),
        ('curve = "circle"\nradius = "big"\n', "radius", "expected a number"),
        ('curve = "circle"\nradius = 1.0\nradus = 2.0\n', "radus", "unknown key"),
        ('curve = "waypoints"\nclosed = true\npoints = [[0, 0], [1, "x"], [2, 2]]\n', "points[1][1]", "number"),
        ('curve = "waypoints"\nclosed = true\npoints = [[0, 0], [1, 1]]\n', "points", "at least 3"),
        ('curve = "waypoints"\npoints = [[0, 0], [1, 1]]\n', "closed", "missing"),
        ("curve = [\n", None, "not valid TOML"),
    ],
)
def test_bad_path_files_name_file_and_key(tmp_path, text, key, message):
    file = tmp_path / "bad.toml"
    file.write_text(text)
    with pytest.raises(ConfigError) as info:
        read_path_file(file)
    assert str(file) in str(info.value)
    if key is not None:
        assert info.value.key == key
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_bad_csv_names_the_line(tmp_path):
    file = tmp_path / "bad.csv"
    file.write_text("0,0\n1,zero\n")
    with pytest.raises(ConfigError, match="line 2"):
        read_path_file(file)
    with pytest.raises(ConfigError, match="file not found"):
        read_path_file(tmp_path / "missing.csv")
    with pytest.raises(ConfigError, match="unknown path file type"):
        read_path_file(tmp_path / "path.txt")


def test_frame_at_agrees_with_frame(lemniscate):
    for s in np.linspace(-3.0, 30.0, 97):
        x, y, theta, kappa = lemniscate.frame_at(float(s))
        frame = lemniscate.frame(s)
        assert (x, y, kappa) == pytest.approx((float(frame.x), float(frame.y), float(frame.kappa)), abs=1e-12)
        assert math.remainder(theta - float(frame.theta), 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
    line = Path.from_waypoints([[0.0, 0.0], [3.0, 0.0]], closed=False)
    assert line.frame_at(-1.0)[:2] == pytest.approx((-1.0, 0.0))  # beyond the ends: the extension
    # Python floats, even for a numpy s (the leader's s): its state message refuses numpy scalars.
    assert all(type(value) is float for value in lemniscate.frame_at(np.float64(3.3)))
