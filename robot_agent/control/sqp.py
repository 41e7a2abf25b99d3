"""A single-shooting Gauss-Newton SQP for least-squares NMPC with linear control constraints.

The problem, for the controls z = (c_0, …, c_{N-1}) flattened, from a known state x_0::

    min_z  Σ_k ‖r_k(x_k, c_k; q_k)‖² + ‖r_T(x_N)‖²,   x_{k+1} = F(x_k, c_k; q_k)
    s.t.   lba ≤ A z ≤ uba,   lbx ≤ z ≤ ubx

with per-step parameters q_k (δ, references, ...). The states are eliminated (single shooting).

One iteration:

1. one call of a compiled CasADi function linearizes the model along the rollout of z and
   finds the unconstrained Gauss-Newton step by a Riccati recursion over the horizon (a
   backward ``mapaccum`` of a small per-step function, then a forward one that also rolls the
   model out at z + Δ): O(N) work, no N n_u × N n_u matrix;
2. when that step meets every bound and row, it is the QP's answer (the QP is convex), and its
   rollout is already there. Otherwise (a few per cent of the QPs in closed loop) a second
   compiled function propagates the sensitivities dx_k/dz (condensing), numpy forms the
   Gauss-Newton QP with H = 2 J'J (positive definite) and g = 2 J'r, and DAQP's dual
   active-set method (compiled C, recursive LDL' updates) solves it exactly; its iterations are
   bounded, so a degenerate QP fails in bounded time instead of stalling the loop;
3. the largest step of 1, ½, ¼, … that lowers the cost is taken (the constraints are linear,
   so every iterate inside them stays inside: the cost alone is the merit function).

Both ways solve the same QP, min ½ Δ'(J'J + λI)Δ + (J'r)'Δ (half of the Gauss-Newton 2 J'J and
2 J'r), with the same λ = 10⁻⁹ (½ + Σ_k ‖∂r_k/∂c_k‖²_F / (N n_u)): λI added to J'J is λI added
to each step's ∂r_k/∂c_k' ∂r_k/∂c_k in the Riccati recursion. The two steps agree to rounding
(tests/test_sqp.py).

Why this shape: every constraint of the robot is linear in the controls (eq. 7 is linear and
the speed limit is a polygon), so the Gauss-Newton Hessian is exact for the constraints and
does not cycle when a limit is active; the per-step function is small, so it compiles in a
fraction of a second, while a compiled condensed Jacobian of the whole horizon took minutes of
gcc. Measured figures are in the README and ``bench/nmpc.py``.
"""

from __future__ import annotations

import math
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


@dataclass
class QPStep:
    """One iteration's linearization at z and its QP step (:meth:`CondensedSQP.qp_step`).

    Attributes:
        path: the states x_1 … x_N at z as columns (n_x × N); the compiled functions' buffer,
            valid until their next call.
        cost: the cost at z.
        step: Δ (N n_u).
        rows: [I; A] Δ, the change of the constrained values [z; A z] for the whole step (a
            buffer as ``path``).
        inside: z itself meets every bound and row (within the tolerance).
        largest: max |Δ|.
        violation: the largest constraint violation at z (0 when feasible).
        trial_states: the states x_0 … x_N at z + Δ, shape (N + 1, n_x), when computed with Δ.
        trial_cost: the cost at z + Δ (nan when not computed).
        trial_violation: the largest constraint violation at z + Δ (nan when not computed).
    """

    path: NDArray
    cost: float
    step: NDArray
    rows: NDArray
    inside: bool
    largest: float
    violation: float
    trial_states: NDArray | None = None
    trial_cost: float = float("nan")
    trial_violation: float = float("nan")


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
        step_model = (x, c, q, x_next, r, (a_k, b_k, rx_k, rc_k))  # the derivatives made above
        self._free_step = native(_riccati_function(name, step_model, cost_step, terminal, n, self._a))
        # One active-set change per constraint that becomes active, and as many drops: far above
        # what real QPs take (the one quadprog never returned on, 60 controls: 97 changes).
        self.qp_iterations = 4 * (n_z + len(self._a))

    # -- evaluation ---------------------------------------------------------------------------
    def rollout(self, x0: NDArray, z: NDArray, q: NDArray) -> tuple[NDArray, float]:
        """(states (N + 1, n_x), cost) of the controls ``z`` from ``x0``; q has shape (n_q, N)."""
        states, cost = self._rollout(x0, z, q)  # z read column-major: c_0, c_1, … as columns
        return _with_start(x0, states), float(cost[0, 0])

    def _gauss_newton(self, x0: NDArray, z: NDArray, q: NDArray) -> tuple[NDArray, NDArray, NDArray, float]:
        """(H, g, states x_1 … x_N as columns (n_x × N, reused by the next call), cost) at z."""
        n, nr = self.horizon, self.n_r
        states, packed, r_terminal, jac_terminal = self._linearize(x0, z, q)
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
        # passes over H fewer. λ (module docstring) is the free step's: ∂r_k/∂c_k is the newest
        # block of step k's rows.
        h = jac.T @ jac
        direct = self._packed_rows[:, :, self.n_z - self.nu :]
        diagonal = h.reshape(-1)[:: self.n_z + 1]  # a view (h is contiguous): no flat iterator
        diagonal += _REGULARIZATION * (0.5 + float(np.vdot(direct, direct)) / self.n_z)
        g = jac.T @ r
        return h, g, states, float(r @ r)

    # -- the QP -------------------------------------------------------------------------------
    def solve_qp(self, h: NDArray, g: NDArray, lower: NDArray, upper: NDArray) -> NDArray:
        """The step: :func:`solve_qp` with this problem's rows A and iteration bound."""
        return solve_qp(h, g, self._a, lower, upper, self.qp_iterations)

    def qp_step(self, x0: NDArray, z: NDArray, q: NDArray, low: NDArray, high: NDArray) -> QPStep:
        """The Gauss-Newton QP at z and its step Δ, for ``low ≤ [I; A] (z + Δ) ≤ high``.

        The free step of the Riccati recursion when it meets the bounds (with its rollout);
        otherwise the condensed QP, solved by DAQP. Raises :class:`QPFailure` when that fails.
        One compiled call either way (the loop runs this once a cycle, after a sleep, where each
        numpy call costs tens of microseconds): the free step, its rollout, and the figures the
        solve decides on, as one vector."""
        path, free, trial_path, rows, below, above, figures = self._free_step(x0, z, q, low, high)
        cost, trial_cost, check, total, most_below, least_above, largest = figures[:, 0].tolist()
        inside = most_below <= _PRIMAL_TOLERANCE and least_above >= -_PRIMAL_TOLERANCE
        violation = max(0.0, most_below, -least_above)
        if check <= _PRIMAL_TOLERANCE and math.isfinite(total):  # met, and no NaN in Δ
            trial_states = _with_start(x0, trial_path)
            step = free[:, 0].copy()
            return QPStep(
                path, cost, step, rows[:, 0], inside, largest, violation, trial_states, trial_cost, max(0.0, check)
            )
        below, above = below[:, 0].copy(), above[:, 0].copy()  # the buffers; the condensed QP calls again
        h, g, path, cost = self._gauss_newton(x0, z, q)
        step = self.solve_qp(h, g, below, above)
        largest = float(np.abs(step).max())
        return QPStep(path, cost, step, np.concatenate([step, self._a @ step]), inside, largest, violation)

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
        states = np.full((self.horizon + 1, self.nx), np.nan)
        cost = violation = float("nan")  # the violation at z, nan while not known
        converged = False
        iterations = 0
        for iterations in range(1, max_iterations + 1):
            try:
                linear = self.qp_step(x0, z, q, low, high)
            except QPFailure:  # z, with the states and cost known of it (none at the start)
                return SQPResult(z, states, cost, iterations, False, False, self.violation(z, low, high))
            step, path, cost = linear.step, linear.path, linear.cost
            if not math.isfinite(step.sum()):  # a NaN or an infinity in Δ
                return SQPResult(z, _with_start(x0, path), cost, iterations, False, False, linear.violation)
            alpha = 1.0
            trial = z + step
            violation = linear.trial_violation
            if linear.trial_states is not None:
                trial_states, trial_cost = linear.trial_states, linear.trial_cost
            else:
                trial_states, trial_cost = self.rollout(x0, trial, q)
            if linear.inside:
                while trial_cost > cost and alpha > _MIN_STEP:
                    alpha *= 0.5
                    trial = z + alpha * step
                    trial_states, trial_cost = self.rollout(x0, trial, q)
                    violation = float("nan")
                if trial_cost > cost:  # no descent along the Gauss-Newton direction: stationary
                    converged = True  # z, its states and its cost stay those of the linearization
                    states, violation = _with_start(x0, path), linear.violation
                    break
            z, states, cost = trial, trial_states, trial_cost
            if alpha * linear.largest < tolerance:
                converged = True
                break
        ok = math.isfinite(float(z.sum()) + float(states.sum()) + cost)  # NaN or inf anywhere: not ok
        if not math.isfinite(violation):
            violation = self.violation(z, low, high)
        return SQPResult(z, states, cost, iterations, converged, ok, violation)

    def violation(self, z: NDArray, low: NDArray, high: NDArray) -> float:
        """The largest amount by which [I; A] z leaves [low, high] (0 when inside)."""
        return _violation(np.concatenate([z, self._a @ z]), low, high)


def _cholesky_solve(matrix, rhs):
    """matrix⁻¹ rhs for a small symmetric positive definite SX ``matrix``: its Cholesky factor
    unrolled, then two triangular solves (which CasADi does by substitution)."""
    n = matrix.size1()
    factor = casadi.SX.zeros(n, n)
    for i in range(n):
        for j in range(i + 1):
            total = matrix[i, j] - casadi.dot(factor[i, :j], factor[j, :j]) if j else matrix[i, j]
            factor[i, j] = casadi.sqrt(total) if i == j else total / factor[j, j]
    return casadi.solve(factor.T, casadi.solve(factor, rhs))


def _riccati_function(
    name: str,
    step_model: tuple,
    cost_step: casadi.Function,
    terminal: casadi.Function,
    horizon: int,
    constraint_matrix: NDArray,
) -> casadi.Function:
    """The free step's compiled function, from the per-step model of :class:`CondensedSQP` (the
    SX symbols x, c, q, the expressions x_next and r_k of them, and their derivatives (A_k, B_k,
    R^x_k, R^c_k)), its stage function (x, c, q) → (x_next, ‖r_k‖²) and terminal function
    x → (r_T, ∂r_T/∂x), and the rows A:

    (x_0, z (N n_u), q (n_q × N), low, high) → (x_1 … x_N at z as columns, the unconstrained
    Gauss-Newton step Δ (N n_u), x_1 … x_N at z + Δ, [I; A] Δ, the step's bounds below = low -
    [I; A] z and above = high - [I; A] z, figures), the figures being (cost at z, cost at z + Δ,
    the largest amount by which [I; A] Δ leaves [below, above], Σ Δ, max below, min above,
    max |Δ|). Σ Δ is NaN when Δ has a NaN (the largest amount is not: C's fmax drops NaN).

    With A_k, B_k, R^x_k, R^c_k the derivatives of x_{k+1} and r_k by x_k and c_k, and R^T that of
    r_T, the linearized problem

        min Σ_k ‖r_k + R^x_k δx_k + R^c_k δc_k‖² + λ‖δc_k‖² + ‖r_T + R^T δx_N‖²,
        δx_{k+1} = A_k δx_k + B_k δc_k,  δx_0 = 0

    is solved by the Riccati recursion: P = R^T'R^T, p = R^T'r_T, then backwards over k

        Q_uu = R^c'R^c + λI + B'PB,  Q_ux = R^c'R^x + B'PA,  q_u = R^c'r + B'p,
        K_k = -Q_uu⁻¹ Q_ux,  k_k = -Q_uu⁻¹ q_u,
        P ← R^x'R^x + A'PA + Q_ux'K_k,  p ← R^x'r + A'p + Q_ux'k_k,

    and forwards δc_k = K_k δx_k + k_k, which is the condensed QP's free step -(J'J + λI)⁻¹J'r."""
    x, c, q, x_next, r, (a_k, b_k, rx_k, rc_k) = step_model
    nx, nu, nr, n = x.size1(), c.size1(), r.size1(), horizon
    pieces = [r, a_k, b_k, rx_k, rc_k]
    sizes = [p.numel() for p in pieces]
    offsets = np.cumsum([0, *sizes])
    linear = casadi.SX.sym("linear", int(offsets[-1]))

    def unpack(packed):
        """(r, A, B, R^x, R^c) of a packed linearization (vec is column-major, as CasADi's)."""
        return [
            casadi.reshape(packed[int(offsets[i]) : int(offsets[i + 1])], *pieces[i].shape) for i in range(len(pieces))
        ]

    forward = casadi.Function(f"{name}_linear_step", [x, c, q], [x_next, casadi.vertcat(*map(casadi.vec, pieces))])
    p_matrix, p_vector = casadi.SX.sym("P", nx, nx), casadi.SX.sym("p", nx)
    regularization = casadi.SX.sym("lambda")
    r_, a_, b_, rx_, rc_ = unpack(linear)
    pa, pb = casadi.mtimes(p_matrix, a_), casadi.mtimes(p_matrix, b_)
    q_uu = casadi.mtimes(rc_.T, rc_) + regularization * casadi.SX.eye(nu) + casadi.mtimes(b_.T, pb)
    q_ux = casadi.mtimes(rc_.T, rx_) + casadi.mtimes(b_.T, pa)
    q_u = casadi.mtimes(rc_.T, r_) + casadi.mtimes(b_.T, p_vector)
    gains = -_cholesky_solve(q_uu, casadi.horzcat(q_ux, q_u))  # [K_k, k_k]
    p_next = casadi.mtimes(rx_.T, rx_) + casadi.mtimes(a_.T, pa) + casadi.mtimes(q_ux.T, gains[:, :nx])
    p_next = 0.5 * (p_next + p_next.T)  # symmetric in exact arithmetic; kept so in rounding
    v_next = casadi.mtimes(rx_.T, r_) + casadi.mtimes(a_.T, p_vector) + casadi.mtimes(q_ux.T, gains[:, nx])
    backward = casadi.Function(
        f"{name}_riccati_step",
        [casadi.vertcat(casadi.vec(p_matrix), p_vector), linear, regularization],
        [casadi.vertcat(casadi.vec(p_next), v_next), casadi.vec(gains)],
    )
    dx, x_trial = casadi.SX.sym("dx", nx), casadi.SX.sym("x_trial", nx)
    gain = casadi.SX.sym("gain", nu * (nx + 1))
    dc = casadi.mtimes(casadi.reshape(gain[: nu * nx], nu, nx), dx) + gain[nu * nx :]
    x_trial_next, trial_cost = cost_step(x_trial, c + dc, q)
    sweep = casadi.Function(
        f"{name}_sweep_step",
        [casadi.vertcat(dx, x_trial), gain, linear, c, q],
        [casadi.vertcat(casadi.mtimes(a_, dx) + casadi.mtimes(b_, dc), x_trial_next), casadi.vertcat(dc, trial_cost)],
    )

    x0 = casadi.MX.sym("x0", nx)
    z = casadi.MX.sym("z", n * nu)
    controls = casadi.reshape(z, nu, n)  # column-major: c_0, c_1, … as columns
    params = casadi.MX.sym("q", q.size1(), n)
    n_rows = n * nu + constraint_matrix.shape[0]
    rows_matrix = casadi.sparsify(casadi.DM(constraint_matrix))
    low, high = casadi.MX.sym("low", n_rows), casadi.MX.sym("high", n_rows)
    values = casadi.vertcat(z, casadi.mtimes(rows_matrix, z))  # [I; A] z
    below, above = low - values, high - values  # below ≤ [I; A] Δ ≤ above
    path, linearization = forward.mapaccum(n)(x0, controls, params)
    r_t, jac_t = terminal(path[:, -1])
    cost = casadi.sumsqr(linearization[:nr, :]) + casadi.sumsqr(r_t)
    direct = linearization[int(offsets[4]) :, :]  # vec(R^c_k), the last piece, of every step
    lam = _REGULARIZATION * (0.5 + casadi.sumsqr(direct) / (n * nu))
    start = casadi.vertcat(casadi.vec(casadi.mtimes(jac_t.T, jac_t)), casadi.mtimes(jac_t.T, r_t))
    _, gains_reversed = backward.mapaccum(n)(start, linearization[:, ::-1], lam)
    swept, steps = sweep.mapaccum(n)(
        casadi.vertcat(casadi.MX.zeros(nx), x0), gains_reversed[:, ::-1], linearization, controls, params
    )
    trial_path = swept[nx:, :]
    r_t_trial, _ = terminal(trial_path[:, -1])
    trial_total = casadi.sum2(steps[nu, :]) + casadi.sumsqr(r_t_trial)
    step = casadi.vec(steps[:nu, :])
    moved = casadi.vertcat(step, casadi.mtimes(rows_matrix, step))  # [I; A] Δ
    figures = casadi.vertcat(
        cost,
        trial_total,
        casadi.mmax(casadi.vertcat(below - moved, moved - above)),
        casadi.sum1(step),
        casadi.mmax(below),
        casadi.mmin(above),
        casadi.mmax(casadi.fabs(step)),
    )
    outputs = [path, step, trial_path, moved, below, above, figures]
    inputs = [x0, z, params, low, high]
    return casadi.Function(f"{name}_free_step", inputs, [casadi.densify(o) for o in outputs])


def _with_start(x0: NDArray, states: NDArray) -> NDArray:
    """The trajectory (N + 1, n_x) of ``x0`` and the states x_1 … x_N given as columns (n_x, N),
    in an array of its own (the compiled functions reuse their output buffers)."""
    trajectory = np.empty((states.shape[1] + 1, len(x0)))
    trajectory[0] = x0
    trajectory[1:] = states.T
    return trajectory


def _meets(step: NDArray, rows: NDArray, lower: NDArray, upper: NDArray) -> bool:
    """``lower ≤ [step; rows] ≤ upper`` within the tolerance DAQP is given; False for a NaN."""
    n = len(step)
    return bool(
        (lower[:n] - step).max() <= _PRIMAL_TOLERANCE
        and (step - upper[:n]).max() <= _PRIMAL_TOLERANCE
        and (lower[n:] - rows).max(initial=-np.inf) <= _PRIMAL_TOLERANCE  # (a problem may have no rows)
        and (rows - upper[n:]).max(initial=-np.inf) <= _PRIMAL_TOLERANCE
    )


def _violation(values: NDArray, low: NDArray, high: NDArray) -> float:
    """The largest amount by which ``values`` leave [low, high] (0 when inside)."""
    return max(0.0, float((low - values).max()), float((values - high).max()))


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
    if info == 0 and _meets(free, a @ free, lower, upper):  # a NaN in the step: on to DAQP
        return free
    step, _, flag, _ = daqp.solve(h, g, a, upper, lower, iter_limit=iterations, primal_tol=_PRIMAL_TOLERANCE)
    if flag != 1:
        raise QPFailure(f"the QP was not solved: {_DAQP_EXIT.get(flag, f'DAQP exit flag {flag}')}")
    return step
