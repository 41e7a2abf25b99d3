"""A condensed Gauss-Newton SQP for least-squares NMPC with linear control constraints.

The problem, for the controls z = (c_0, …, c_{N-1}) flattened, from a known state x_0::

    min_z  Σ_k ‖r_k(x_k, c_k; q_k)‖² + ‖r_T(x_N)‖²,   x_{k+1} = F(x_k, c_k; q_k)
    s.t.   lba ≤ A z ≤ uba,   lbx ≤ z ≤ ubx

with per-step parameters q_k (δ, references, ...). The states are eliminated (single shooting).

One iteration:

1. one call of a compiled CasADi function (``mapaccum`` of a small per-step function) integrates
   the model over the horizon and propagates the sensitivities dx_k/dz alongside (condensing),
   returning the residuals r and their Jacobian J;
2. numpy forms the Gauss-Newton QP with H = 2 J'J (positive definite) and g = 2 J'r;
3. the QP is solved by the Goldfarb-Idnani dual active-set method (``quadprog``), on the
   constraint rows that are active or nearly so; rows that the answer violates are added and it
   is solved again, so the result is the exact solution of the full QP;
4. the largest step of 1, ½, ¼, … that lowers the cost is taken (the constraints are linear,
   so every iterate inside them stays inside: the cost alone is the merit function).

Why this shape: every constraint of the robot is linear in the controls (eq. 7 is linear and
the speed limit is a polygon), so the Gauss-Newton Hessian is exact for the constraints and
does not cycle when a limit is active; the per-step function is small, so it compiles in a
fraction of a second, while a compiled condensed Jacobian of the whole horizon took minutes of
gcc. Measured figures are in the README and ``bench/nmpc.py``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import casadi
import numpy as np
import quadprog
from numpy.typing import NDArray

from robot_agent.control.compiled import native

_REGULARIZATION = 1e-9
_MIN_STEP = 1.0 / 32.0
_NEAR_ACTIVE = 1e-3  # rows within this slack of their bound at the current point join the QP
_ROW_TOLERANCE = 1e-9


def _jacobian_gather(n: int, nr: int, nu: int) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Index arrays (source row, source column, target row, target column) placing the packed
    per-step Jacobian rows into J, (N n_r + n_rt) × (N n_u).

    Column k of the packed output holds r_k, then vec() (column-major) of the rows of r_k in
    relative order: block d is the column block of c_{k-d}. Doing this re-layout in the generated
    C instead, as N² slice copies, was slower than one numpy gather.
    """
    src_row, src_col, dst_row, dst_col = [], [], [], []
    for k in range(n):
        for d in range(k + 1):
            for i in range(nr):
                for m in range(nu):
                    src_row.append(nr + (d * nu + m) * nr + i)
                    src_col.append(k)
                    dst_row.append(k * nr + i)
                    dst_col.append((k - d) * nu + m)
    return np.array(src_row), np.array(src_col), np.array(dst_row), np.array(dst_col)


class QPFailure(RuntimeError):
    """The QP could not be solved (infeasible or numerically broken)."""


@dataclass
class SQPResult:
    """Outcome of :meth:`CondensedSQP.solve`.

    Attributes:
        z: the controls found, flattened (N n_u).
        states: the predicted states x_0 … x_N, shape (N + 1, n_x).
        cost: the cost at z.
        iterations: SQP iterations done.
        converged: the last step was below the tolerance.
        ok: every QP succeeded and z, the states and the cost are finite.
    """

    z: NDArray
    states: NDArray
    cost: float
    iterations: int
    converged: bool
    ok: bool


class CondensedSQP:
    """The NLP above, built (and compiled) once, then solved each cycle.

    Args:
        n_states, n_controls, n_parameters: sizes of x_k, c_k and q_k.
        horizon: N.
        step: (x, c, q) → x_next, symbolic (CasADi SX).
        stage_residual: (x, c, q) → r_k, symbolic.
        terminal_residual: x → r_T, symbolic.
        constraint_matrix: A, shape (rows, N n_u).
    """

    def __init__(
        self,
        n_states: int,
        n_controls: int,
        n_parameters: int,
        horizon: int,
        step: Callable,
        stage_residual: Callable,
        terminal_residual: Callable,
        constraint_matrix: NDArray,
        name: str,
    ) -> None:
        nx, nu, n = n_states, n_controls, horizon
        self.nx, self.nu, self.horizon = nx, nu, n
        n_z = n * nu
        self.n_z = n_z
        x = casadi.SX.sym("x", nx)
        c = casadi.SX.sym("c", nu)
        q = casadi.SX.sym("q", n_parameters)
        x_next = step(x, c, q)
        r = stage_residual(x, c, q)
        self.n_r = nr = r.size1()
        # Sensitivities ride along with the state. T_k (n_x × N n_u) holds dx_k/dc_{k-1-d} in its
        # block d: the newest block first, so the update is the same every step (mapaccum):
        #   T_{k+1} = [B_k, A_k T_k without its last block],   A_k = ∂x_{k+1}/∂x_k, B_k = ∂x_{k+1}/∂c_k,
        # and the Jacobian rows of r_k in the same relative order are [∂r_k/∂c_k, ∂r_k/∂x_k T_k ...].
        sensitivity = casadi.SX.sym("T", nx, n_z)
        kept = sensitivity[:, : n_z - nu]
        a_k, b_k = casadi.jacobian(x_next, x), casadi.jacobian(x_next, c)
        rx_k, rc_k = casadi.jacobian(r, x), casadi.jacobian(r, c)
        augmented = casadi.vertcat(x, casadi.vec(sensitivity))
        augmented_next = casadi.vertcat(x_next, casadi.vec(casadi.horzcat(b_k, casadi.mtimes(a_k, kept))))
        rows = casadi.horzcat(rc_k, casadi.mtimes(rx_k, kept))
        linear_step = casadi.Function(
            f"{name}_step", [augmented, c, q], [augmented_next, casadi.vertcat(r, casadi.vec(rows))]
        )
        cost_step = casadi.Function(f"{name}_cost_step", [x, c, q], [x_next, casadi.sumsqr(r)])
        r_terminal = terminal_residual(x)
        self.n_rt = r_terminal.size1()
        terminal = casadi.Function(f"{name}_terminal", [x], [r_terminal, casadi.jacobian(r_terminal, x)])
        # The problem itself, per step, for baselines and diagnostics (bench/nmpc.py):
        # (x, c, q) -> (x_next, ‖r_k‖²) and x_N -> (r_T, ∂r_T/∂x).
        self.stage_function = cost_step
        self.terminal_function = terminal

        # Two functions of (x_0, controls (n_u × N), q (n_q × N)): the linearization and the cost.
        x0 = casadi.MX.sym("x0", nx)
        controls = casadi.MX.sym("controls", nu, n)
        params = casadi.MX.sym("q", n_parameters, n)
        start = casadi.vertcat(x0, casadi.MX.zeros(nx * n_z))
        augmented_path, packed = linear_step.mapaccum(n)(start, controls, params)
        final = augmented_path[:, -1]
        r_t, jac_t = terminal(final[:nx])
        jac_terminal = casadi.mtimes(jac_t, casadi.reshape(final[nx:], nx, n_z))
        outputs = [augmented_path[:nx, :], packed, r_t, jac_terminal]
        self._linearize = native(
            casadi.Function(f"{name}_linearize", [x0, controls, params], [casadi.densify(o) for o in outputs])
        )
        self._gather = _jacobian_gather(n, nr, nu)
        # The terminal rows come in relative order too: block d is c_{N-1-d}.
        self._terminal_columns = np.concatenate([np.arange((n - 1 - d) * nu, (n - d) * nu) for d in range(n)])
        self._jacobian = np.zeros((n * nr + self.n_rt, n_z))
        self._diagonal = np.diag_indices(n_z)
        states, costs = cost_step.mapaccum(n)(x0, controls, params)
        r_t_cost, _ = terminal(states[:, -1])
        total = casadi.sum2(costs) + casadi.sumsqr(r_t_cost)
        self._rollout = native(
            casadi.Function(f"{name}_rollout", [x0, controls, params], [casadi.densify(states), casadi.densify(total)])
        )

        a = np.asarray(constraint_matrix, dtype=float)
        # One-sided rows C Δ ≥ b for quadprog: A, -A, I, -I (infinite bounds are dropped per solve).
        self._rows = np.vstack([a, -a, np.eye(n_z), -np.eye(n_z)])
        self._working = np.zeros(len(self._rows), dtype=bool)  # rows active in the last QP

    # -- evaluation ---------------------------------------------------------------------------
    def rollout(self, x0: NDArray, z: NDArray, q: NDArray) -> tuple[NDArray, float]:
        """(states (N + 1, n_x), cost) of the controls ``z`` from ``x0``; q has shape (n_q, N)."""
        states, cost = self._rollout(x0, np.reshape(z, (self.horizon, self.nu)).T, q)
        return np.column_stack([x0, states]).T, float(cost[0, 0])

    def _gauss_newton(self, x0: NDArray, z: NDArray, q: NDArray) -> tuple[NDArray, NDArray, NDArray, float]:
        """(H, g, states, cost) of the Gauss-Newton QP at z."""
        n, nr = self.horizon, self.n_r
        states, packed, r_terminal, jac_terminal = self._linearize(x0, np.reshape(z, (n, self.nu)).T, q)
        jac = self._jacobian  # the zeros above the block diagonal never change
        src_row, src_col, dst_row, dst_col = self._gather
        jac[dst_row, dst_col] = packed[src_row, src_col]
        jac[n * nr :, self._terminal_columns] = jac_terminal
        r = np.concatenate([packed[:nr].T.ravel(), r_terminal.ravel()])
        h = 2.0 * (jac.T @ jac)
        h[self._diagonal] += _REGULARIZATION * (1.0 + np.trace(h) / self.n_z)
        g = 2.0 * (jac.T @ r)
        return h, g, np.column_stack([x0, states]).T, float(r @ r)

    # -- the QP -------------------------------------------------------------------------------
    def solve_qp(self, h: NDArray, g: NDArray, rows: NDArray, bounds: NDArray) -> NDArray:
        """min ½ Δ'HΔ + g'Δ subject to rows @ Δ ≥ bounds. The single call into the QP solver."""
        if len(bounds) == 0:
            return -np.linalg.solve(h, g)
        try:
            return quadprog.solve_qp(h, -g, np.ascontiguousarray(rows.T), bounds)[0]
        except ValueError as exc:  # quadprog's word for infeasible or not positive definite
            raise QPFailure(str(exc)) from None

    def _solve_screened(self, h: NDArray, g: NDArray, slack: NDArray, finite: NDArray) -> NDArray:
        """The full QP, solved on the active and nearly active rows plus whatever the answer violates."""
        # Rows C Δ ≥ b with b = -slack at Δ = 0 (slack ≥ 0 means the row holds now).
        working = finite & (self._working | (slack < _NEAR_ACTIVE))
        for _ in range(8):
            chosen = np.flatnonzero(working)
            step = self.solve_qp(h, g, self._rows[chosen], -slack[chosen])
            values = self._rows @ step + slack
            violated = finite & ~working & (values < -_ROW_TOLERANCE)
            if not violated.any():
                self._working = working & (values < _ROW_TOLERANCE)
                return step
            working |= violated
        chosen = np.flatnonzero(finite)
        return self.solve_qp(h, g, self._rows[chosen], -slack[chosen])

    # -- the solve ----------------------------------------------------------------------------
    def solve(
        self,
        x0: NDArray,
        q: NDArray,
        z0: NDArray,
        lower: NDArray,
        upper: NDArray,
        lbx: NDArray,
        ubx: NDArray,
        max_iterations: int,
        tolerance: float,
    ) -> SQPResult:
        """Gauss-Newton SQP from the controls ``z0`` (need not be feasible); q has shape (n_q, N)."""
        z = np.array(z0, dtype=float)
        a = self._rows[: len(lower)]
        bounds = np.concatenate([lower, -upper, lbx, -ubx])
        finite = np.isfinite(bounds)
        inside = False
        states = np.full((self.horizon + 1, self.nx), np.nan)
        cost = float("nan")
        converged = False
        iterations = 0
        for iterations in range(1, max_iterations + 1):
            h, g, states, cost = self._gauss_newton(x0, z, q)
            slack = np.concatenate([a @ z, -(a @ z), z, -z]) - bounds
            slack[~finite] = np.inf
            inside = bool(np.all(slack[finite] >= -_ROW_TOLERANCE))
            try:
                step = self._solve_screened(h, g, slack, finite)
            except QPFailure:
                return SQPResult(z, states, cost, iterations, False, False)
            if not np.all(np.isfinite(step)):
                return SQPResult(z, states, cost, iterations, False, False)
            alpha = 1.0
            trial = z + step
            trial_states, trial_cost = self.rollout(x0, trial, q)
            if inside:
                while trial_cost > cost and alpha > _MIN_STEP:
                    alpha *= 0.5
                    trial = z + alpha * step
                    trial_states, trial_cost = self.rollout(x0, trial, q)
                if trial_cost > cost:  # no descent along the Gauss-Newton direction: stationary
                    converged = True
                    break
            z, states, cost = trial, trial_states, trial_cost
            if float(np.max(np.abs(alpha * step))) < tolerance:
                converged = True
                break
        ok = bool(np.all(np.isfinite(z)) and np.all(np.isfinite(states)) and np.isfinite(cost))
        return SQPResult(z, states, cost, iterations, converged, ok)
