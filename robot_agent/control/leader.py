"""The leader's NMPC: path following with the virtual vehicle's rate ṡ in the cost (paper, IV-A).

The state is the pose error (x_e, y_e, θ_e) in the path frame at the virtual vehicle's arc length
s (eq. 13), plus s itself; the decision variables per step are the body velocity (u, v, ω) and
ṡ, so the optimizer chooses how fast the reference point advances. The cost is eq. 9 with

    F = x_e' Q x_e + u_e' R u_e + w_s (ṡ - u_o)²

(the last term makes ṡ track the desired speed u_o), integrated as Σ δ F over the horizon, plus
the terminal penalty V = ½ x_e' x_e of eq. 11 at the end. The curvature along the horizon is
k(s) of the *predicted* s. The desired heading is the path tangent, θ_b = θ_r.

How k(s) enters the model: before each solve, k is fitted by a Chebyshev polynomial of degree
12 over the arc the horizon can reach, [s_k, s_k + ṡ_max N δ], and the coefficients are
parameters of the solve; the model evaluates that polynomial at its predicted s (Clenshaw's
recurrence, plain arithmetic). On the lemniscate this is exact to 1e-8 1/m (degree 8 already
is, over any 1.6 m); a B-spline interpolant call inside the model cost 4× more per solve.

The controller owns the virtual vehicle: ``reset(pose)`` puts s at the pose's projection, and
s moves at the applied ṡ. Given the time of each solve (``now``, the fleet clock the plans are
stamped with), s at a solve is the last solve's s moved on along its planned ṡ sequence for the
time since (ṡ piecewise constant on its δ grid, the last one held beyond the horizon): exactly
what a follower extrapolates from the last plan (:func:`~robot_agent.geometry.planned_arc.planned_arc`,
which ``robot_agent.formation.reference.arc_at`` calls too), for gaps up
to ``max_gap_s``, the followers' plan timeout. A stall of the leader's loop (a 150 ms pause of
its process, of the whole machine) then leaves its s where its followers already put theirs,
and their references do not jump back when its plans resume. A longer gap is a lost leader for the followers,
and moves s by ``max_gap_s`` only. A hold is not a stall: ``pause(now)`` (the loop's cycles in
which the robot may not move) stops s where it is, and the next solve starts from there.
Without ``now`` (tests, benches), s advances by ṡ_k|k δ_k per solve, which runs slower than the
clock whenever a cycle overruns or δ changes between the solve and the sleep: the agent always
passes ``now``.
The solution carries what the leader broadcasts: s_k, the optimal sequence
ṡ_k|k … ṡ_k+N-1|k and δ_k.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi
import numpy as np
from numpy.typing import NDArray

from robot_agent.control.models import path_following, rk4
from robot_agent.control.mpc import ModelPredictiveController, Solution
from robot_agent.control.settings import MPCSettings
from robot_agent.control.terminal import leader_terminal_control
from robot_agent.geometry import Path, _kernels
from robot_agent.geometry.planned_arc import planned_arc

_CURVATURE_DEGREE = 12
MAX_GAP_S = 0.5  # default of the most time between two solves that moves s [s]: the plan timeout
# Layout of the parameter vector.
_DT, _SPEED, _REACH, _COEFFICIENTS = 0, 1, 2, 3


def _clenshaw(t, coefficients):
    """Σ c_j T_j(t) by Clenshaw's recurrence (works on CasADi symbols and floats)."""
    b1 = b2 = 0.0
    for c in reversed(coefficients[1:]):
        b1, b2 = 2.0 * t * b1 - b2 + c, b1
    return t * b1 - b2 + coefficients[0]


@dataclass(frozen=True)
class LeaderSolution(Solution):
    """A leader solve: :class:`Solution` plus what the leader broadcasts.

    Attributes:
        s: the virtual vehicle's cumulative arc length s_k at the start of this step [m].
        s_dot: the optimal ṡ sequence ṡ_k|k … ṡ_k+N-1|k [m/s], one per step of length ``dt``.
        path_s: predicted s at each step, shape (N + 1,) [m].
        frame: the path at s, (x, y, θ_r, k) [m, m, rad, 1/m]: the virtual vehicle's point and
            heading, in whose frame ``errors`` are taken.
    """

    s: float
    s_dot: NDArray
    path_s: NDArray
    frame: tuple[float, float, float, float]


class LeaderMPC(ModelPredictiveController):
    """Path-following NMPC of the leader; build once, ``reset`` once, then ``solve`` each cycle."""

    def __init__(self, path: Path, settings: MPCSettings, max_gap_s: float = MAX_GAP_S) -> None:
        """``max_gap_s``: the most time between two solves that moves s [s]; give the fleet's
        plan timeout, the longest a follower extrapolates a plan."""
        if not (math.isfinite(max_gap_s) and max_gap_s > 0.0):
            raise ValueError(f"max_gap_s must be > 0 s, got {max_gap_s!r}")
        self.path, self.max_gap_s = path, max_gap_s
        sqrt_q = np.sqrt(settings.weights.q)
        sqrt_r = np.sqrt(settings.weights.r)
        sqrt_w = math.sqrt(settings.path_rate_weight)
        degree = _CURVATURE_DEGREE
        nodes = np.cos(np.pi * (np.arange(degree + 1) + 0.5) / (degree + 1))  # Chebyshev points
        self._fit_nodes = (nodes + 1.0) / 2.0  # fractions of the reachable arc
        self._fit = np.ascontiguousarray(np.linalg.pinv(np.polynomial.chebyshev.chebvander(nodes, degree)))
        self._tables = path.tables()
        self._coefficients = np.zeros(degree + 1)  # the fit's, written by each solve

        def kappa(sigma, q):
            """k at arc length s_k + σ from the Chebyshev coefficients in q."""
            return _clenshaw(2.0 * sigma / q[_REACH] - 1.0, [q[_COEFFICIENTS + j] for j in range(degree + 1)])

        # State (x_e, y_e, θ_e, σ) with σ the arc length since s_k; control (u, v, ω, ṡ);
        # parameters q = (δ, u_o, reachable arc, Chebyshev coefficients of k), the same every step.
        def step(x, c, q):
            def rate(state):
                xdot, _ = path_following(state, c, kappa(state[3], q))
                return casadi.vertcat(xdot, c[3])

            return rk4(rate, x, q[_DT])

        def stage_residual(x, c, q):
            _, u_e = path_following(x, c, kappa(x[3], q))
            return casadi.sqrt(q[_DT]) * casadi.vertcat(sqrt_r * u_e, sqrt_w * (c[3] - q[_SPEED]), sqrt_q * x[:3])

        def terminal_residual(x):
            return math.sqrt(0.5) * x[:3]  # eq. 11: V = ½ x_e' x_e

        n_parameters = _COEFFICIENTS + degree + 1
        super().__init__(settings, 4, 4, n_parameters, step, stage_residual, terminal_residual, "leader")
        # Step k's parameters in row k, the same in every row; the transpose is the (n_q, N) the
        # SQP takes. Written in place by each solve (two numpy calls where a tile took five).
        self._parameters = np.zeros((settings.horizon, n_parameters))
        # The virtual vehicle: s at the last solve (or reset), the ṡ sequence it planned (ṡ_k|k
        # first, the one applied), its δ_k, and the solve's time (None: untimed, or a reset); s
        # itself is derived from these.
        self._vehicle: tuple[float, tuple[float, ...], float, float | None] | None = None

    def _path_parameters(self, pose: tuple[float, float, float], s_now: float, dt: float):
        """(errors (x_e, y_e, θ_e) at s_now [m, m, rad], reachable arc [m], Chebyshev
        coefficients of k over it (a buffer, rewritten by the next call), the path at s_now
        (x, y, θ_r, k)).

        One C call (robot_agent/geometry/_kernels.c): the virtual vehicle's point and k at the
        fit's nodes, from the path's own quintics (what :meth:`Path.frame` evaluates).
        """
        reach = max(self.settings.limits.max_path_rate * self.settings.horizon * dt, 1e-3)
        t = self._tables
        x_e, y_e, theta_e, *frame = _kernels.path_window(
            pose[0], pose[1], pose[2], s_now, reach, self._fit_nodes, self._fit,
            t.nodes, t.spans, t.coefficients, t.length, t.closed, t.start, t.end, self._coefficients,
        )  # fmt: skip
        return (x_e, y_e, theta_e), reach, self._coefficients, tuple(frame)

    # -- virtual vehicle ----------------------------------------------------------------------
    @property
    def s(self) -> float:
        """The virtual vehicle's cumulative arc length one step after the last solve [m]."""
        if self._vehicle is None:
            raise RuntimeError("LeaderMPC: call reset(pose) before using the virtual vehicle")
        s, rates, step, _ = self._vehicle
        return s + rates[0] * step

    def reset(self, pose: tuple[float, float, float], s_guess: float | None = None, window: float = 1.0) -> float:
        """Put the virtual vehicle at the projection of ``pose`` (near ``s_guess`` if given)."""
        s = self.path.project(pose[:2], s_guess, window).s
        self._stand_at(s)
        self.forget_plan()
        return s

    def _stand_at(self, s: float) -> None:
        """The virtual vehicle at rest at ``s``, untimed: the next solve starts there."""
        self._vehicle = (s, (0.0,), 0.0, None)

    def pause(self, now: float | None) -> None:
        """The robot stands still from ``now`` (fleet time [s]; the loop holds, its wheels get
        zero): s stops where the last plan had taken it by then, and the next solve starts from
        there however long the hold lasts."""
        if self._vehicle is not None:
            self._stand_at(self._s_at(now))

    def _s_at(self, now: float | None) -> float:
        """s at a solve at ``now``: the last solve's s moved on along its planned ṡ for the time
        since (at most ``max_gap_s``, never backwards), or one step on without times."""
        s = self.s  # raises before a reset
        assert self._vehicle is not None
        s_last, rates, step, stamp = self._vehicle
        if now is None or stamp is None:
            return s
        return planned_arc(s_last, rates, step, min(max(now - stamp, 0.0), self.max_gap_s))

    def errors(self, pose: tuple[float, float, float]) -> NDArray:
        """(x_e, y_e, θ_e) of ``pose`` in the path frame at the virtual vehicle [m, m, rad]."""
        return np.array(self._path_parameters(pose, self.s, 0.05)[0])

    # -- the cycle ----------------------------------------------------------------------------
    def solve(
        self,
        pose: tuple[float, float, float],
        dt: float,
        desired_speed: float | None = None,
        now: float | None = None,
    ) -> LeaderSolution:
        """One NMPC step from the robot ``pose`` (x, y, θ) [m, m, rad], world frame.

        ``dt`` is this cycle's step length δ_k [s]; ``desired_speed`` overrides u_o (e.g. 0 to
        bring the virtual vehicle to rest); ``now`` [s] is the time of this solve on the clock
        the plans are stamped with (see the module docstring for how s moves with and without).
        """
        u_o = self.settings.desired_speed if desired_speed is None else float(desired_speed)
        if not 0.0 <= u_o <= self.settings.limits.max_path_rate:
            raise ValueError(f"desired speed {u_o} m/s outside [0, {self.settings.limits.max_path_rate}]")
        if now is not None and not math.isfinite(now):
            raise ValueError(f"the time of the solve must be a finite number of seconds, got {now}")
        s_now = self._s_at(now)
        error, reach, coefficients, frame = self._path_parameters(pose, s_now, dt)
        parameters = self._parameters
        parameters[:, _COEFFICIENTS:] = coefficients
        parameters[:, :_COEFFICIENTS] = (dt, u_o, reach)
        x0 = np.array([*error, 0.0])

        def terminal() -> NDArray:
            return leader_terminal_control(error, frame[3], self.settings.terminal, u_o)

        plan, states, stats = self._optimize(x0, parameters.T, dt, terminal)
        # The QP meets 0 ≤ ṡ ≤ max within its tolerance (1e-9): at a standstill of the virtual
        # vehicle that is ṡ = -1e-10, which would make s run backwards and the plan invalid.
        s_dot = np.clip(plan[:, 3], 0.0, self.settings.limits.max_path_rate)
        path_s = s_now + states[:, 3]
        self._vehicle = (s_now, tuple(s_dot.tolist()), dt, now)
        return LeaderSolution(
            command=plan[0, :3].copy(),
            controls=plan,
            errors=states[:, :3],
            dt=dt,
            stats=stats,
            s=s_now,
            s_dot=s_dot,
            path_s=path_s,
            frame=frame,
        )

    def predicted_poses(self, solution: LeaderSolution) -> NDArray:
        """World poses (x, y, θ) of the predicted trajectory, shape (N + 1, 3)."""
        frame = self.path.frame(solution.path_s)
        c, s = np.cos(frame.theta), np.sin(frame.theta)
        x_e, y_e, theta_e = solution.errors.T
        return np.column_stack([frame.x + c * x_e - s * y_e, frame.y + s * x_e + c * y_e, frame.theta + theta_e])
