"""Plane curves r(t) = (x(t), y(t)) with exact derivatives, the raw material of a :class:`Path`.

A curve is parameterized by some t (not arc length). :class:`Path` re-parameterizes it by arc
length. Two kinds exist:

* :class:`ParametricCurve`: closed-form x(t), y(t) written with CasADi operations; the
  derivatives up to third order come from CasADi's automatic differentiation, so a new curve
  needs no hand-derived formulas. :func:`lemniscate` is the paper's eq. 16.
* :class:`SplineCurve`: a C2 cubic spline through waypoints, parameterized by chord length
  (periodic for closed paths, natural ends for open ones). Its third derivative jumps at the
  waypoints, which are therefore reported as ``breakpoints``.

Units: metres for positions; t is dimensionless for parametric curves and metres (chord
length) for splines.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import casadi
import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from scipy.interpolate import CubicSpline


class Curve(Protocol):
    """What :class:`Path` needs of a curve."""

    name: str
    t_start: float
    t_end: float
    closed: bool

    @property
    def breakpoints(self) -> NDArray:
        """Parameter values, start and end included, between which the curve is C∞."""
        ...

    def derivatives(self, t: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """r, r', r'', r''' at parameters ``t`` (shape (n,)), each of shape (2, n)."""
        ...

    def speed(self, t: NDArray) -> NDArray:
        """|r'(t)| at parameters ``t`` (shape (n,)); cheaper than :meth:`derivatives`."""
        ...


@dataclass
class ParametricCurve:
    """A curve given by closed-form expressions in t, differentiated by CasADi.

    Attributes:
        name: shown in logs and plots.
        x, y: functions of a CasADi symbol t returning CasADi expressions [m].
        t_start, t_end: parameter range; for a closed curve r(t_start) = r(t_end).
        closed: whether the curve is a loop.
    """

    name: str
    x: Callable[[casadi.SX], casadi.SX]
    y: Callable[[casadi.SX], casadi.SX]
    t_start: float
    t_end: float
    closed: bool
    _function: casadi.Function = field(init=False, repr=False)
    _speed: casadi.Function = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.t_end > self.t_start:
            raise ValueError(f"{self.name}: t_end must exceed t_start")
        t = casadi.SX.sym("t")
        orders = [casadi.vertcat(self.x(t), self.y(t))]
        for _ in range(3):
            orders.append(casadi.jacobian(orders[-1], t))
        self._function = casadi.Function("curve", [t], orders)
        self._speed = casadi.Function("speed", [t], [casadi.norm_2(orders[1])])

    @property
    def breakpoints(self) -> NDArray:
        return np.array([self.t_start, self.t_end])

    def derivatives(self, t: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        t = np.asarray(t, dtype=float).reshape(1, -1)
        # A CasADi function of a scalar, called with a row, is evaluated column by column.
        r, d1, d2, d3 = (np.array(value) for value in self._function(t))
        return r, d1, d2, d3

    def speed(self, t: NDArray) -> NDArray:
        t = np.asarray(t, dtype=float).reshape(1, -1)
        if not t.size:
            return np.zeros(0)
        # Mapped over the row in one call: several times faster than column by column, for the
        # arc-length table a path builds at every start.
        return np.array(self._speed.map(t.shape[1])(t)).ravel()


def lemniscate(a: float = 2.3, center: tuple[float, float] = (0.0, 0.0)) -> ParametricCurve:
    """The paper's path, eq. 16: Bernoulli's lemniscate with half-width ``a`` [m].

    x = a cos t / (1 + sin² t), y = a sin t cos t / (1 + sin² t), t ∈ [0, 2π). It starts at
    (a, 0) heading +y, crosses itself at the centre, and its tightest radius is a/3.
    """
    if not a > 0.0:
        raise ValueError(f"lemniscate half-width a must be > 0 m, got {a}")
    cx, cy = center
    return ParametricCurve(
        name=f"lemniscate(a={a:g})",
        x=lambda t: cx + a * casadi.cos(t) / (1 + casadi.sin(t) ** 2),
        y=lambda t: cy + a * casadi.sin(t) * casadi.cos(t) / (1 + casadi.sin(t) ** 2),
        t_start=0.0,
        t_end=2.0 * np.pi,
        closed=True,
    )


def ellipse(a: float, b: float, center: tuple[float, float] = (0.0, 0.0)) -> ParametricCurve:
    """An ellipse with semi-axes ``a`` (along x) and ``b`` (along y) [m], counter-clockwise."""
    if not (a > 0.0 and b > 0.0):
        raise ValueError(f"ellipse semi-axes must be > 0 m, got a={a}, b={b}")
    cx, cy = center
    return ParametricCurve(
        name=f"ellipse(a={a:g}, b={b:g})",
        x=lambda t: cx + a * casadi.cos(t),
        y=lambda t: cy + b * casadi.sin(t),
        t_start=0.0,
        t_end=2.0 * np.pi,
        closed=True,
    )


def circle(radius: float, center: tuple[float, float] = (0.0, 0.0)) -> ParametricCurve:
    """A circle of ``radius`` [m], counter-clockwise, starting at angle 0."""
    curve = ellipse(radius, radius, center)
    curve.name = f"circle(r={radius:g})"
    return curve


@dataclass
class SplineCurve:
    """A C2 cubic spline through waypoints, parameterized by cumulative chord length [m].

    A closed spline is periodic (the last waypoint joins the first smoothly); an open one has
    natural ends (zero second derivative). Consecutive duplicate waypoints are rejected.
    """

    name: str
    points: NDArray
    closed: bool
    t_start: float = field(init=False)
    t_end: float = field(init=False)
    _knots: NDArray = field(init=False, repr=False)
    _spline: CubicSpline = field(init=False, repr=False)

    def __post_init__(self) -> None:
        points = np.asarray(self.points, dtype=float)
        if points.ndim != 2 or points.shape[1] != 2:
            raise ValueError(f"waypoints must be an array of (x, y) pairs, got shape {points.shape}")
        if not np.all(np.isfinite(points)):
            raise ValueError("waypoints must be finite numbers")
        if self.closed and len(points) > 1 and np.allclose(points[0], points[-1], atol=1e-9):
            points = points[:-1]  # a closed file may repeat its first point at the end
        minimum = 3 if self.closed else 2
        if len(points) < minimum:
            kind = "a closed" if self.closed else "an open"
            raise ValueError(f"{kind} path needs at least {minimum} distinct waypoints")
        loop = np.vstack([points, points[:1]]) if self.closed else points
        chords = np.linalg.norm(np.diff(loop, axis=0), axis=1)
        if np.any(chords < 1e-6):
            index = int(np.argmin(chords))
            raise ValueError(f"waypoints {index} and {index + 1} coincide")
        knots = np.concatenate([[0.0], np.cumsum(chords)])
        boundary = "periodic" if self.closed else "natural"
        # Imported here, not at the top: scipy.interpolate takes 0.4 s to import, half of the
        # agent's start-up imports, and the paper's path (a lemniscate) needs no spline.
        from scipy.interpolate import CubicSpline

        self.points = points
        self._knots = knots
        self._spline = CubicSpline(knots, loop, axis=0, bc_type=boundary)
        self.t_start = 0.0
        self.t_end = float(knots[-1])

    @property
    def breakpoints(self) -> NDArray:
        return self._knots

    def derivatives(self, t: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        t = np.asarray(t, dtype=float)
        values = [self._spline(t, nu=order).T for order in range(4)]
        return values[0], values[1], values[2], values[3]

    def speed(self, t: NDArray) -> NDArray:
        return np.linalg.norm(self._spline(np.asarray(t, dtype=float), nu=1), axis=-1)


def read_waypoints_csv(text: str) -> NDArray:
    """Parse ``x,y`` lines (an optional header line, ``#`` comments, blank lines allowed).

    Raises ValueError naming the line number of the first bad line.
    """
    rows: list[tuple[float, float]] = []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.split("#", 1)[0].strip()
        if not stripped:
            continue
        fields = [item.strip() for item in stripped.replace(";", ",").split(",")]
        if len(fields) < 2:
            raise ValueError(f"line {number}: expected 'x,y', got {line.strip()!r}")
        try:
            x, y = float(fields[0]), float(fields[1])
        except ValueError:
            if not rows and not any(ch.isdigit() for ch in fields[0]):
                continue  # header line such as "x,y"
            raise ValueError(f"line {number}: expected two numbers, got {line.strip()!r}") from None
        if not (np.isfinite(x) and np.isfinite(y)):
            raise ValueError(f"line {number}: coordinates must be finite")
        rows.append((x, y))
    return np.array(rows, dtype=float).reshape(-1, 2)


def as_points(values: ArrayLike) -> NDArray:
    """Waypoints as an (n, 2) float array."""
    return np.asarray(values, dtype=float).reshape(-1, 2)
