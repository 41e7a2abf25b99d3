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
3. the QP is solved exactly by DAQP's dual active-set method (compiled C, recursive LDL'
   updates), which starts from the Newton step of H and adds only the constraints that the
   answer violates; its iterations are bounded, so a degenerate QP fails in bounded time
   instead of stalling the loop;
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
import daqp
import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from robot_agent.control.compiled import native

_REGULARIZATION = 1e-9
_MIN_STEP = 1.0 / 32.0
_PRIMAL_TOLERANCE = 1e-9  # how far a constraint may be violated and still count as met
# DAQP's exit flags other than 1 (solved), as its documentation names them.
_DAQP_EXIT = {
    2: "solved with soft constraints violated",
    -1: "infeasible",
    -2: "cycling detected",
    -3: "unbounded",
    -4: "iteration limit reached",
    -5: "not convex",
    -6: "initial active set overdetermined",
}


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
        violation: the largest constraint violation at z (0 when feasible).
    """

    z: NDArray
    states: NDArray
    cost: float
    iterations: int
    converged: bool
    ok: bool
    violation: float = 0.0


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
        # Sensitivities ride along with the state. T_k (n_x × N n_u) holds dx_k/dc_{k-N+j} in its
        # block j, right-aligned (block N-1 is the newest control), so the update is the same every
        # step (mapaccum) and the blocks end in absolute order at k = N:
        #   T_{k+1} = [A_k T_k without its first block, B_k],   A_k = ∂x_{k+1}/∂x_k, B_k = ∂x_{k+1}/∂c_k.
        # The Jacobian rows of r_k come in the same alignment, block j for c_{k+1-N+j}: followed
        # by N-1 zero blocks, row block k of J in absolute order is the window of N blocks starting
        # at block N-1-k, so one strided view of the padded rows is the whole J (no gather).
        sensitivity = casadi.SX.sym("T", nx, n_z)
        kept = sensitivity[:, nu:]
        a_k, b_k = casadi.jacobian(x_next, x), casadi.jacobian(x_next, c)
        rx_k, rc_k = casadi.jacobian(r, x), casadi.jacobian(r, c)
        augmented = casadi.vertcat(x, casadi.vec(sensitivity))
        augmented_next = casadi.vertcat(x_next, casadi.vec(casadi.horzcat(casadi.mtimes(a_k, kept), b_k)))
        rows = casadi.horzcat(casadi.mtimes(rx_k, kept), rc_k)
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
        self._jacobian = np.zeros((n * nr + self.n_rt, n_z))
        self._residuals = np.zeros(n * nr + self.n_rt)
        self._jacobian_stage = self._jacobian[: n * nr].reshape(n, nr, n_z)
        self._residual_stage = self._residuals[: n * nr].reshape(n, nr)
        # Each step's rows, then N-1 zero blocks; row block k of J in absolute order is the
        # window of N blocks from block N-1-k: one strided view of this buffer, made once.
        self._padded = np.zeros((n, nr, 2 * n_z - nu))
        _, row, item = self._padded.strides
        self._stage_view = np.lib.stride_tricks.as_strided(
            self._padded.ravel()[(n - 1) * nu :],
            shape=(n, nr, n_z),
            strides=(nr * row - nu * item, row, item),
            writeable=False,
        )
        self._viewed = None  # the linearization's output buffer the views below are of
        states, costs = cost_step.mapaccum(n)(x0, controls, params)
        r_t_cost, _ = terminal(states[:, -1])
        total = casadi.sum2(costs) + casadi.sumsqr(r_t_cost)
        self._rollout = native(
            casadi.Function(f"{name}_rollout", [x0, controls, params], [casadi.densify(states), casadi.densify(total)])
        )

        self._a = np.ascontiguousarray(constraint_matrix, dtype=float)
        # One active-set change per constraint that becomes active, and as many drops: far above
        # what real QPs take (the one quadprog never returned on, 60 controls: 97 changes).
        self.qp_iterations = 4 * (n_z + len(self._a))

    # -- evaluation ---------------------------------------------------------------------------
    def rollout(self, x0: NDArray, z: NDArray, q: NDArray) -> tuple[NDArray, float]:
        """(states (N + 1, n_x), cost) of the controls ``z`` from ``x0``; q has shape (n_q, N)."""
        states, cost = self._rollout(x0, np.reshape(z, (self.horizon, self.nu)).T, q)
        return _with_start(x0, states), float(cost[0, 0])

    def _gauss_newton(self, x0: NDArray, z: NDArray, q: NDArray) -> tuple[NDArray, NDArray, NDArray, float]:
        """(H, g, states x_1 … x_N as columns (n_x × N, reused by the next call), cost) at z."""
        n, nr = self.horizon, self.n_r
        states, packed, r_terminal, jac_terminal = self._linearize(x0, np.reshape(z, (n, self.nu)).T, q)
        if packed is not self._viewed:  # the compiled function reuses its output buffers: views last
            # packed is column-major: step k's column is r_k, then vec(rows_k), rows_k transposed
            self._packed_rows = packed[nr:].T.reshape(n, self.n_z, nr).transpose(0, 2, 1)
            self._packed_r = packed[:nr].T
            # Views only; where reshaping had to copy (CasADi's own evaluation, new arrays each
            # call), nothing is kept for the next call.
            views = np.shares_memory(self._packed_rows, packed) and np.shares_memory(self._packed_r, packed)
            self._viewed = packed if views else None
        self._padded[:, :, : self.n_z] = self._packed_rows
        jac, r = self._jacobian, self._residuals
        self._jacobian_stage[...] = self._stage_view
        jac[n * nr :] = jac_terminal
        self._residual_stage[...] = self._packed_r
        r[n * nr :] = r_terminal.ravel()
        # Half the Gauss-Newton Hessian 2 J'J and half the gradient 2 J'r: the same QP step, two
        # passes over H fewer. The regularization is halved with them (0.5 + mean diagonal of
        # J'J is half of 1 + that of 2 J'J), so every step is the one of the full-scale problem.
        h = jac.T @ jac
        diagonal = h.reshape(-1)[:: self.n_z + 1]  # a view (h is contiguous): no flat iterator
        diagonal += _REGULARIZATION * (0.5 + diagonal.sum() / self.n_z)
        g = jac.T @ r
        return h, g, states, float(r @ r)

    # -- the QP -------------------------------------------------------------------------------
    def solve_qp(self, h: NDArray, g: NDArray, lower: NDArray, upper: NDArray) -> NDArray:
        """The step: :func:`solve_qp` with this problem's rows A and iteration bound."""
        return solve_qp(h, g, self._a, lower, upper, self.qp_iterations)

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
        """Gauss-Newton SQP from the controls ``z0`` (need not be feasible); q has shape (n_q, N).

        ``lower ≤ A z ≤ upper`` and ``lbx ≤ z ≤ ubx``, ±inf where a side is free."""
        z = np.array(z0, dtype=float)
        low = np.concatenate([lbx, lower])
        high = np.concatenate([ubx, upper])
        values = np.concatenate([z, self._a @ z])  # [I; A] z, kept for the z of the moment
        states = np.full((self.horizon + 1, self.nx), np.nan)
        cost = float("nan")
        converged = False
        iterations = 0
        for iterations in range(1, max_iterations + 1):
            h, g, path, cost = self._gauss_newton(x0, z, q)
            # the step's bounds: lower - [I; A] z ≤ [I; A] Δ ≤ upper - [I; A] z
            below, above = low - values, high - values
            inside = bool(below.max() <= _PRIMAL_TOLERANCE and above.min() >= -_PRIMAL_TOLERANCE)
            try:
                step = self.solve_qp(h, g, below, above)
            except QPFailure:
                step = None
            if step is None or not np.isfinite(step).all():
                violation = _violation(values, low, high)
                return SQPResult(z, _with_start(x0, path), cost, iterations, False, False, violation)
            alpha = 1.0
            trial = z + step
            trial_states, trial_cost = self.rollout(x0, trial, q)
            if inside:
                while trial_cost > cost and alpha > _MIN_STEP:
                    alpha *= 0.5
                    trial = z + alpha * step
                    trial_states, trial_cost = self.rollout(x0, trial, q)
                if trial_cost > cost:  # no descent along the Gauss-Newton direction: stationary
                    converged = True  # z, its states and its cost stay those of the linearization
                    states = _with_start(x0, path)
                    break
            z, states, cost = trial, trial_states, trial_cost
            values = np.concatenate([z, self._a @ z])
            if alpha * float(np.abs(step).max()) < tolerance:
                converged = True
                break
        ok = bool(np.isfinite(z).all() and np.isfinite(states).all() and np.isfinite(cost))
        violation = _violation(values, low, high)
        return SQPResult(z, states, cost, iterations, converged, ok, violation)


def _with_start(x0: NDArray, states: NDArray) -> NDArray:
    """The trajectory (N + 1, n_x) of ``x0`` and the states x_1 … x_N given as columns (n_x, N),
    in an array of its own (the compiled functions reuse their output buffers)."""
    trajectory = np.empty((states.shape[1] + 1, len(x0)))
    trajectory[0] = x0
    trajectory[1:] = states.T
    return trajectory


def _violation(values: NDArray, low: NDArray, high: NDArray) -> float:
    """The largest amount by which ``values`` leave [low, high] (0 when inside)."""
    return max(0.0, float(np.max(low - values)), float(np.max(values - high)))


def solve_qp(h: NDArray, g: NDArray, a: NDArray, lower: NDArray, upper: NDArray, iterations: int) -> NDArray:
    """min ½ Δ'HΔ + g'Δ subject to lower ≤ [I; A] Δ ≤ upper (the n simple bounds first, then
    the rows of A; ±inf where a side is free), H symmetric positive definite.

    DAQP's dual active-set method with at most ``iterations`` changes of the active set: a QP
    that does not finish by then (or is infeasible, or cycles) raises :class:`QPFailure`, so a
    solve can never stall the control loop. quadprog, used here before, has no such bound and
    did stall it (``tests/data/quadprog_never_returns.npz``, see ``tests/test_sqp.py``).

    First the unconstrained minimizer -H⁻¹g (Cholesky): when it meets every bound and row (within the
    tolerance DAQP is given) it is the QP's answer (the QP is convex), and DAQP, whose set-up
    alone (every row of A through H's factor) costs more than that solve, is not called. In closed
    loop on the paper's path that is 96 % of the leader's QPs (bench/nmpc.py)."""
    _, free, info = lapack.dposv(h, -g)  # Cholesky (H is positive definite): LAPACK, no wrapper
    if info == 0:
        n, rows = len(free), a @ free
        # Every bound and row met; a NaN in the step fails every comparison (on to DAQP).
        if (
            (lower[:n] - free).max() <= _PRIMAL_TOLERANCE
            and (free - upper[:n]).max() <= _PRIMAL_TOLERANCE
            and (lower[n:] - rows).max(initial=-np.inf) <= _PRIMAL_TOLERANCE  # (a problem may have no rows)
            and (rows - upper[n:]).max(initial=-np.inf) <= _PRIMAL_TOLERANCE
        ):
            return free
    step, _, flag, _ = daqp.solve(h, g, a, upper, lower, iter_limit=iterations, primal_tol=_PRIMAL_TOLERANCE)
    if flag != 1:
        raise QPFailure(f"the QP was not solved: {_DAQP_EXIT.get(flag, f'DAQP exit flag {flag}')}")
    return step
