"""A reference path parameterized by arc length s [m] (paper, sections II and V).

How it is represented
---------------------
A :class:`Path` is built once from a curve r(t) (:mod:`robot_agent.geometry.curves`):

1. the arc length s(t) is integrated with Gauss-Legendre quadrature on a fine t grid;
2. nodes are placed in s, no farther apart than ``spacing`` and on every breakpoint of the
   curve (waypoints of a spline), and t(s) is found at each node by Newton's method;
3. at both ends of every segment between nodes, the exact values of x, y, the tangent angle
   θ_r, the curvature k and dk/ds are taken from the curve's derivatives;
4. x, y and θ_r are interpolated between nodes by quintic Hermite polynomials that match value,
   first and second derivative at both ends (x' = cos θ, x'' = -k sin θ, y' = sin θ,
   y'' = k cos θ, θ' = k, θ'' = dk/ds).

Evaluation is then a table lookup and a polynomial, vectorized over numpy arrays: curvature is
the first and dk/ds the second derivative of the θ polynomial, so they are consistent with the
heading. With the default 5 mm spacing the interpolation error is far below the 1e-4 m / 1e-3
relative curvature accuracy the tests demand (measured in ``tests/test_path.py``).

Frames and conventions
----------------------
World frame (x, y) in metres; θ_r(s) is the tangent angle in (-π, π]; k(s) [1/m] is positive
when the path turns left; the left normal is (-sin θ_r, cos θ_r). On a closed path s wraps
modulo the length, so cumulative arc lengths (several laps) are valid arguments. On an open path
the path is extended beyond both ends by straight lines along the end tangents.
"""

from __future__ import annotations

import bisect
import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robot_agent.geometry import curves as _curves
from robot_agent.geometry.angles import wrap_angle, wrap_angles
from robot_agent.geometry.curves import Curve

_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(8)
_NEWTON_ITERATIONS = 3
# Parameter sub-intervals for the arc-length table, over the whole curve and per piece.
_ARC_TABLE_INTERVALS = 2048
_MIN_INTERVALS_PER_PIECE = 16


@dataclass(frozen=True)
class PathFrame:
    """The path at arc lengths s: position [m], tangent angle [rad], curvature [1/m], dk/ds [1/m²]."""

    s: NDArray
    x: NDArray
    y: NDArray
    theta: NDArray
    kappa: NDArray
    dkappa: NDArray


@dataclass(frozen=True)
class PathTables:
    """A path's segments as :meth:`Path.tables` gives them: the nodes' arc lengths [m]
    (segments + 1), the segments' lengths [m], their quintic coefficients in τ = (s - s_j) / h_j,
    lowest order first, for x, y, θ (unwrapped), k and dk/ds (segments × 5 × 6), the length
    [m], whether it is closed, and (x, y, θ) at its start and end [m, m, rad]."""

    nodes: NDArray
    spans: NDArray
    coefficients: NDArray
    length: float
    closed: bool
    start: NDArray
    end: NDArray


@dataclass(frozen=True)
class Projection:
    """The point of the path nearest to a query point.

    Attributes:
        s: arc length of the nearest point [m], in the same (cumulative) frame as the guess.
        lateral: signed distance of the query point from the path, positive to the left [m].
        distance: unsigned distance [m].
    """

    s: float
    lateral: float
    distance: float


def _quintic_coefficients(f0, d0, dd0, f1, d1, dd1, h):
    """Coefficients c0..c5 in τ ∈ [0, 1] of the quintic Hermite polynomial (arrays, per segment)."""
    a0, a1, a2 = f0, h * d0, 0.5 * h * h * dd0
    delta = f1 - a0 - a1 - a2
    slope = h * d1 - a1 - 2.0 * a2
    bend = h * h * dd1 - 2.0 * a2
    c3 = 10.0 * delta - 4.0 * slope + 0.5 * bend
    c4 = -15.0 * delta + 7.0 * slope - bend
    c5 = 6.0 * delta - 3.0 * slope + 0.5 * bend
    return np.stack([a0, a1, a2, c3, c4, c5], axis=-1)


def _horner(coefficients: NDArray, tau: NDArray) -> NDArray:
    """Evaluate polynomials (coefficients (..., n), lowest order first) at τ (broadcast)."""
    result = coefficients[..., -1]
    for index in range(coefficients.shape[-1] - 2, -1, -1):
        result = result * tau + coefficients[..., index]
    return result


_D1 = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
_D2 = np.array([2.0, 6.0, 12.0, 20.0])


class Path:
    """A planar path numerically parameterized by arc length. Build with the class methods."""

    def __init__(self, curve: Curve, spacing: float = 0.005) -> None:
        if not spacing > 0.0:
            raise ValueError(f"node spacing must be > 0 m, got {spacing}")
        self.name = curve.name
        self.closed = bool(curve.closed)
        self._build(curve, spacing)

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def lemniscate(cls, a: float = 2.3, center: tuple[float, float] = (0.0, 0.0)) -> Path:
        """The paper's eq. 16 with half-width ``a`` [m] (a = 2.3 m: 12.061 m long)."""
        return cls(_curves.lemniscate(a, center))

    @classmethod
    def circle(cls, radius: float, center: tuple[float, float] = (0.0, 0.0)) -> Path:
        return cls(_curves.circle(radius, center))

    @classmethod
    def ellipse(cls, a: float, b: float, center: tuple[float, float] = (0.0, 0.0)) -> Path:
        return cls(_curves.ellipse(a, b, center))

    @classmethod
    def from_waypoints(cls, points: ArrayLike, closed: bool, name: str = "waypoints") -> Path:
        """A C2 cubic spline through (x, y) waypoints [m], closed (periodic) or open."""
        return cls(_curves.SplineCurve(name, _curves.as_points(points), closed))

    def _build(self, curve: Curve, spacing: float) -> None:
        breaks = np.asarray(curve.breakpoints, dtype=float)
        span = breaks[-1] - breaks[0]
        # 1. arc-length table s(t) on a t grid that contains every breakpoint.
        pieces = []
        for t0, t1 in itertools.pairwise(breaks):
            count = max(_MIN_INTERVALS_PER_PIECE, math.ceil(_ARC_TABLE_INTERVALS * (t1 - t0) / span))
            pieces.append(np.linspace(t0, t1, count + 1)[:-1])
        t_grid = np.concatenate([*pieces, breaks[-1:]])
        lengths = self._integrate_speed(curve, t_grid[:-1], t_grid[1:])
        s_grid = np.concatenate([[0.0], np.cumsum(lengths)])
        self.length = float(s_grid[-1])
        if not self.length > 1e-6:
            raise ValueError(f"{self.name}: path length is zero")

        # 2. nodes in s: every breakpoint, at most `spacing` apart in between.
        s_breaks = np.interp(breaks, t_grid, s_grid)
        node_s, node_t = [], []
        for k in range(len(breaks) - 1):
            count = max(1, math.ceil((s_breaks[k + 1] - s_breaks[k]) / spacing))
            s_piece = np.linspace(s_breaks[k], s_breaks[k + 1], count + 1)[:-1]
            t_piece = self._invert_arc_length(curve, s_piece, t_grid, s_grid, breaks[k], breaks[k + 1])
            t_piece[0] = breaks[k]
            node_s.append(s_piece)
            node_t.append(t_piece)
        s_nodes = np.concatenate([*node_s, [self.length]])
        t_nodes = np.concatenate([*node_t, [breaks[-1]]])

        # 3. exact values at both ends of each segment; at a breakpoint taken just inside the
        #    segment, so that a jump of dk/ds at a spline waypoint is represented on each side.
        h = np.diff(s_nodes)
        inset = 1e-9 * np.diff(t_nodes)
        at_break = np.isin(t_nodes, breaks[1:-1])
        start = self._exact(curve, t_nodes[:-1] + np.where(at_break[:-1], inset, 0.0))
        end = self._exact(curve, t_nodes[1:] - np.where(at_break[1:], inset, 0.0))
        theta = np.unwrap(np.column_stack([start[2], end[2]]).ravel()).reshape(-1, 2)

        # 4. quintic Hermite coefficients per segment.
        x0, y0, _, k0, dk0 = start
        x1, y1, _, k1, dk1 = end
        th0, th1 = theta[:, 0], theta[:, 1]
        ctheta = _quintic_coefficients(th0, k0, dk0, th1, k1, dk1, h)
        zeros = np.zeros((len(h), 1))
        # One table, rows x, y, θ, k, dk/ds, as polynomials in τ = (s - s_j) / h_j: one Horner
        # pass evaluates everything (numpy's per-call cost dominates for small inputs).
        self._coefficients = np.stack(
            [
                _quintic_coefficients(x0, np.cos(th0), -k0 * np.sin(th0), x1, np.cos(th1), -k1 * np.sin(th1), h),
                _quintic_coefficients(y0, np.sin(th0), k0 * np.cos(th0), y1, np.sin(th1), k1 * np.cos(th1), h),
                ctheta,
                np.hstack([ctheta[:, 1:] * _D1, zeros]) / h[:, None],
                np.hstack([ctheta[:, 2:] * _D2, zeros, zeros]) / (h * h)[:, None],
            ],
            axis=1,
        )
        self._s_nodes = s_nodes
        self._h = h
        self._last = len(h) - 1
        self._rows: list | None = None  # plain-Python copy of the coefficients, for frame_at
        self._nodes: list[float] = []  # and of the nodes' s
        self._spans: list[float] = []  # and of the segments' lengths
        self._start = (float(x0[0]), float(y0[0]), float(th0[0]))
        self._end = (float(x1[-1]), float(y1[-1]), float(th1[-1]))
        self._tables: PathTables | None = None  # made by tables() when first asked

    @classmethod
    def _integrate_speed(cls, curve: Curve, t0: NDArray, t1: NDArray) -> NDArray:
        """∫ |r'(t)| dt over each interval [t0, t1] (8-point Gauss-Legendre)."""
        half = 0.5 * (t1 - t0)
        nodes = (0.5 * (t0 + t1))[:, None] + half[:, None] * _GAUSS_X[None, :]
        return half * (curve.speed(nodes.ravel()).reshape(nodes.shape) @ _GAUSS_W)

    @classmethod
    def _invert_arc_length(cls, curve, s, t_grid, s_grid, t_low, t_high) -> NDArray:
        """t with s(t) = s, by Newton's method from the tabulated s(t)."""
        t = np.interp(s, s_grid, t_grid)
        for _ in range(_NEWTON_ITERATIONS):
            index = np.clip(np.searchsorted(t_grid, t, side="right") - 1, 0, len(t_grid) - 2)
            s_of_t = s_grid[index] + cls._integrate_speed(curve, t_grid[index], t)
            t = np.clip(t - (s_of_t - s) / curve.speed(t), t_low, t_high)
        return t

    @staticmethod
    def _exact(curve: Curve, t: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray]:
        """x, y, θ_r, k, dk/ds from the curve's derivatives at parameters t."""
        r, d1, d2, d3 = curve.derivatives(t)
        speed_sq = d1[0] ** 2 + d1[1] ** 2
        speed = np.sqrt(speed_sq)
        if np.any(speed < 1e-9):
            raise ValueError(f"{curve.name}: the curve has a point of zero speed (a cusp)")
        cross = d1[0] * d2[1] - d1[1] * d2[0]
        cross_rate = d1[0] * d3[1] - d1[1] * d3[0]
        dot = d1[0] * d2[0] + d1[1] * d2[1]
        kappa = cross / speed**3
        dkappa_dt = cross_rate / speed**3 - 3.0 * cross * dot / speed**5
        return r[0], r[1], np.arctan2(d1[1], d1[0]), kappa, dkappa_dt / speed

    # -- evaluation ---------------------------------------------------------------------------
    def wrap(self, s: ArrayLike) -> NDArray:
        """Arc length folded into [0, length) on a closed path; unchanged on an open one."""
        s = np.asarray(s, dtype=float)
        return np.mod(s, self.length) if self.closed else s

    def _locate(self, s: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """(wrapped s, segment index, τ in [0, 1]) for the interpolation."""
        s = self.wrap(s)
        clipped = np.minimum(np.maximum(s, 0.0), self.length)
        index = np.minimum(np.searchsorted(self._s_nodes, clipped, side="right") - 1, self._last)
        tau = (clipped - self._s_nodes[index]) / self._h[index]
        return s, index, tau

    def _evaluate(self, s: ArrayLike) -> tuple[NDArray, ...]:
        """(s, x, y, θ unwrapped, k, dk/ds) at arc lengths s (arrays of the shape of s)."""
        s, index, tau = self._locate(s)
        values = _horner(self._coefficients[index], tau[..., None])
        x, y, theta, kappa, dkappa = np.moveaxis(values, -1, 0)
        if not self.closed and (np.any(s < 0.0) or np.any(s > self.length)):
            # Straight extensions along the end tangents.
            for mask, (x0, y0, th), ds in (
                (s < 0.0, self._start, s),
                (s > self.length, self._end, s - self.length),
            ):
                x = np.where(mask, x0 + ds * math.cos(th), x)
                y = np.where(mask, y0 + ds * math.sin(th), y)
                theta = np.where(mask, th, theta)
                kappa = np.where(mask, 0.0, kappa)
                dkappa = np.where(mask, 0.0, dkappa)
        return s, x, y, theta, kappa, dkappa

    def point(self, s: ArrayLike) -> NDArray:
        """Position r(s) [m], shape (..., 2) for s of shape (...)."""
        _, x, y, _, _, _ = self._evaluate(s)
        return np.stack([x, y], axis=-1)

    def heading(self, s: ArrayLike) -> NDArray:
        """Tangent angle θ_r(s) [rad] in (-π, π]."""
        return wrap_angles(self._evaluate(s)[3])

    def curvature(self, s: ArrayLike) -> NDArray:
        """Curvature k(s) [1/m], positive when the path turns left."""
        return self._evaluate(s)[4]

    def curvature_derivative(self, s: ArrayLike) -> NDArray:
        """dk/ds [1/m²]."""
        return self._evaluate(s)[5]

    def tangent(self, s: ArrayLike) -> NDArray:
        """Unit tangent (cos θ_r, sin θ_r), shape (..., 2)."""
        theta = self.heading(s)
        return np.stack([np.cos(theta), np.sin(theta)], axis=-1)

    def normal(self, s: ArrayLike) -> NDArray:
        """Unit left normal (-sin θ_r, cos θ_r), shape (..., 2)."""
        theta = self.heading(s)
        return np.stack([-np.sin(theta), np.cos(theta)], axis=-1)

    def frame(self, s: ArrayLike) -> PathFrame:
        """Everything about the path at s in one call (arrays of the shape of s)."""
        s = np.asarray(s, dtype=float)
        _, x, y, theta, kappa, dkappa = self._evaluate(s)
        return PathFrame(s=s, x=x, y=y, theta=wrap_angles(theta), kappa=kappa, dkappa=dkappa)

    def tables(self) -> PathTables:
        """The piecewise quintics themselves, for the compiled reference
        (robot_agent/geometry/_kernels.c), which evaluates what :meth:`frame` does."""
        if self._tables is None:
            self._tables = PathTables(
                self._s_nodes, self._h, self._coefficients, self.length, self.closed,
                np.array(self._start), np.array(self._end),
            )  # fmt: skip
        return self._tables

    def frame_at(self, s: float) -> tuple[float, float, float, float]:
        """(x, y, θ_r, k) at one arc length, as Python floats: for the control loop, where a
        numpy call's fixed cost (tens of µs) exceeds the arithmetic. Same values as :meth:`frame`."""
        s = float(s)  # a numpy scalar would make every value one (and a message refuse them)
        if self.closed:
            s = s % self.length
        elif not 0.0 <= s <= self.length:
            frame = self.frame(s)
            return float(frame.x), float(frame.y), float(frame.theta), float(frame.kappa)
        if self._rows is None:
            self._rows = self._coefficients.tolist()
            self._nodes = self._s_nodes.tolist()
            self._spans = self._h.tolist()
        rows, nodes = self._rows, self._nodes
        index = min(bisect.bisect_right(nodes, s) - 1, self._last)
        tau = (s - nodes[index]) / self._spans[index]
        values = []
        for row in rows[index][:4]:
            value = row[5]
            for coefficient in reversed(row[:5]):
                value = value * tau + coefficient
            values.append(value)
        x, y, theta, kappa = values
        return x, y, wrap_angle(theta), kappa

    def sample(self, spacing: float = 0.01) -> PathFrame:
        """The path at evenly spaced s over one length (end included), e.g. for interpolants."""
        count = max(2, math.ceil(self.length / spacing) + 1)
        return self.frame(np.linspace(0.0, self.length, count))

    # -- projection ---------------------------------------------------------------------------
    def project(
        self,
        point: ArrayLike,
        s_guess: float | None = None,
        window: float = 1.0,
        resolution: float = 0.01,
    ) -> Projection:
        """The nearest path point to ``point`` (x, y) [m].

        With ``s_guess`` the search is *local*: only arc lengths within ``window`` [m] of the
        guess are considered, so on the lemniscate's crossing the projection stays on the
        branch the robot is on, and the returned s is continuous with the guess (cumulative on
        closed paths). Without a guess the whole path is searched.
        """
        p = np.asarray(point, dtype=float).reshape(2)
        if s_guess is None:
            low, high = (0.0, self.length) if self.closed else (-window, self.length + window)
        else:
            low, high = s_guess - window, s_guess + window
        candidates = np.linspace(low, high, max(3, math.ceil((high - low) / resolution) + 1))
        offsets = self.point(candidates) - p
        s = float(candidates[np.argmin(np.einsum("ij,ij->i", offsets, offsets))])
        # Newton on f(s) = (r(s) - p)·t(s) = 0, with f'(s) = 1 - k (p - r)·n.
        for _ in range(6):
            frame = self.frame(s)
            dx, dy = float(frame.x) - p[0], float(frame.y) - p[1]
            th, kappa = float(frame.theta), float(frame.kappa)
            f = dx * math.cos(th) + dy * math.sin(th)
            lateral = -(dx * -math.sin(th) + dy * math.cos(th))
            slope = 1.0 - kappa * lateral
            step = f / slope if slope > 0.1 else f
            s = min(max(s - step, low), high)
            if abs(step) < 1e-12:
                break
        offset = p - self.point(s)
        normal = self.normal(s)
        lateral = float(offset @ normal)
        return Projection(s=float(s), lateral=lateral, distance=float(np.hypot(*offset)))
