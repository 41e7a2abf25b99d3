"""The condensed SQP on small problems whose answers are known: exactness, the iteration bound of
its QP, and the corner case of a first iteration without descent."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize, nnls

from robot_agent.control.sqp import CondensedSQP, QPFailure, solve_qp

DATA = Path(__file__).resolve().parent / "data"


def integrator(horizon: int, rows: np.ndarray | None = None) -> CondensedSQP:
    """x_{k+1} = x_k + c_k (two states, two controls); r_k = (x_k - q_k, 0.1 c_k), r_T = x_N."""
    return CondensedSQP(
        n_states=2,
        n_controls=2,
        n_parameters=2,
        horizon=horizon,
        step=lambda x, c, q: x + c,
        stage_residual=lambda x, c, q: np.array([1.0, 1.0, 0.1, 0.1]) * _stack(x - q, c),
        terminal_residual=lambda x: x,
        constraint_matrix=np.zeros((0, 2 * horizon)) if rows is None else rows,
        name=f"test_integrator_{horizon}_{0 if rows is None else len(rows)}",
    )


def _stack(a, b):
    import casadi

    return casadi.vertcat(a, b)


def regularization(sqp: CondensedSQP, jac: np.ndarray) -> float:
    """λ of the module docstring: 10⁻⁹ (½ + Σ_k ‖∂r_k/∂c_k‖²_F / (N n_u)), from J's diagonal blocks."""
    from robot_agent.control.sqp import _REGULARIZATION

    nr, nu = sqp.n_r, sqp.nu
    direct = sum(np.sum(jac[k * nr : (k + 1) * nr, k * nu : (k + 1) * nu] ** 2) for k in range(sqp.horizon))
    return _REGULARIZATION * (0.5 + direct / sqp.n_z)


def solve(sqp: CondensedSQP, x0, target, lower, upper, lbx, ubx, iterations=20):
    q = np.tile(np.asarray(target, dtype=float)[:, None], (1, sqp.horizon))
    return sqp.solve(
        np.asarray(x0, dtype=float), q, np.zeros(sqp.n_z), lower, upper, lbx, ubx, iterations, 1e-10
    )  # fmt: skip


def test_the_constrained_answer_matches_an_independent_solver():
    """A linear problem (the model is linear): one Gauss-Newton QP is the whole answer, and the
    bounds and the coupled rows (c_0 + c_1 ≤ 0.3 per step) are met with the right multipliers."""
    n = 4
    rows = np.zeros((n, 2 * n))
    for k in range(n):
        rows[k, 2 * k : 2 * k + 2] = 1.0
    sqp = integrator(n, rows)
    inf = np.full(n, np.inf)
    result = solve(sqp, (0.0, 0.0), (2.0, 1.0), -inf, np.full(n, 0.3), np.full(2 * n, -0.5), np.full(2 * n, 0.25))
    assert result.ok and result.violation <= 1e-9
    z = result.z.reshape(n, 2)
    np.testing.assert_array_less(z.sum(axis=1), 0.3 + 1e-9)
    np.testing.assert_array_less(z, 0.25 + 1e-9)
    # Against an independent solver (scipy's SLSQP) on the same QP.
    h, g, _, _ = sqp._gauss_newton(np.zeros(2), np.zeros(2 * n), np.tile([[2.0], [1.0]], (1, n)))
    reference = minimize(
        lambda z: 0.5 * z @ h @ z + g @ z, np.zeros(2 * n), jac=lambda z: h @ z + g, method="SLSQP",
        bounds=[(-0.5, 0.25)] * (2 * n), constraints=[{"type": "ineq", "fun": lambda z: 0.3 - rows @ z}],
        options={"ftol": 1e-14, "maxiter": 500},
    )  # fmt: skip
    assert reference.success, reference.message
    np.testing.assert_allclose(result.z, reference.x, atol=1e-6)


def test_the_qp_has_a_bounded_number_of_iterations():
    """Today's hazard: quadprog's active-set loop has no bound, and one QP of a follower in CI
    never returned (the loop stopped, the drives lost the host heartbeat and quick-stopped, the
    process hung). Now a QP that needs more active-set changes than allowed fails in bounded
    time, as a QPFailure the controller falls back from."""
    n = 6
    sqp = integrator(n)
    inf = np.full(0, np.inf)
    bounds = np.full(2 * n, 0.1)
    h, g, _, _ = sqp._gauss_newton(np.zeros(2), np.zeros(2 * n), np.tile([[2.0], [1.0]], (1, n)))
    step = sqp.solve_qp(h, g, -bounds, bounds)  # every control ends at a bound: 12 changes
    np.testing.assert_allclose(np.abs(step), bounds, atol=1e-9)
    sqp.qp_iterations = 3
    with pytest.raises(QPFailure, match="iteration limit"):
        sqp.solve_qp(h, g, -bounds, bounds)
    result = solve(sqp, (0.0, 0.0), (2.0, 1.0), inf, inf, -bounds, bounds)
    assert not result.ok


def test_an_infeasible_qp_is_a_failure_not_an_answer():
    sqp = integrator(2)
    h, g, _, _ = sqp._gauss_newton(np.zeros(2), np.zeros(4), np.ones((2, 2)))
    with pytest.raises(QPFailure, match="infeasible"):
        sqp.solve_qp(h, g, np.full(4, 1.0), np.full(4, -1.0))


def test_no_descent_on_the_first_iteration_keeps_the_rollout():
    """When the first iteration's line search finds no descent, the answer is
    the starting point with its states and cost (it was NaN states and ok = False).

    r = c³ - 1 from c = 0.01: the Gauss-Newton step (≈ 3300) is so long that even 1/32 of it
    raises the cost, so no step is taken."""
    sqp = CondensedSQP(
        n_states=1, n_controls=1, n_parameters=1, horizon=1,
        step=lambda x, c, q: x + c, stage_residual=lambda x, c, q: c**3 - 1.0,
        terminal_residual=lambda x: 0.0 * x, constraint_matrix=np.zeros((0, 1)), name="test_cubic",
    )  # fmt: skip
    free = np.full(1, np.inf)
    result = sqp.solve(np.zeros(1), np.zeros((1, 1)), np.full(1, 0.01), free[:0], free[:0], -free, free, 5, 1e-9)
    assert result.converged and result.iterations == 1
    assert result.ok, result
    np.testing.assert_allclose(result.z, 0.01)
    np.testing.assert_allclose(result.states, [[0.0], [0.01]])
    assert result.cost == pytest.approx((0.01**3 - 1.0) ** 2)


def test_a_qp_on_which_quadprog_never_returns_is_solved():
    """A QP captured from a follower with the omni-sim configuration (60 controls, 289 rows of
    [A; -A; I; -I], H well conditioned): quadprog 0.1.14, the solver before, never returned on
    it (killed after 10 s; a follower in CI hung in it for 60 s). It is solved, exactly."""
    data = np.load(DATA / "quadprog_never_returns.npz")
    h, g, rows, lower = data["h"], data["g"], data["rows"], data["lower"]
    free = np.full(len(g), np.inf)
    step = solve_qp(h, g, rows, np.concatenate([-free, lower]), np.full(len(g) + len(rows), np.inf), 4 * len(rows))
    assert np.min(rows @ step - lower) >= -1e-9
    # Optimal (the QP is convex): H Δ + g = Σ λ_i row_i over the rows at their bound, λ ≥ 0
    # (the multipliers found independently, by non-negative least squares).
    active = np.flatnonzero(rows @ step - lower < 1e-8)
    _, residual = nnls(rows[active].T, h @ step + g)
    assert residual <= 1e-8 * (1.0 + np.linalg.norm(g)), residual


def test_a_qp_whose_free_minimizer_is_feasible_skips_daqp(monkeypatch):
    """The fast path: when -H⁻¹g meets every bound and row it is the answer, exactly DAQP's, and
    DAQP is not called; with one row violated DAQP is called and its answer is returned."""
    import robot_agent.control.sqp as module

    rng = np.random.default_rng(4)
    m = rng.normal(size=(6, 6))
    h, g = m @ m.T + 6 * np.eye(6), rng.normal(size=6)
    free = np.linalg.solve(h, -g)
    rows = rng.normal(size=(3, 6))
    wide = np.full(9, 10.0 * (1.0 + np.abs(np.concatenate([free, rows @ free])).max()))
    expected, _, flag, _ = module.daqp.solve(h, g, rows, wide, -wide)
    assert flag == 1
    calls = []
    real = module.daqp.solve
    monkeypatch.setattr(module.daqp, "solve", lambda *a, **k: calls.append(1) or real(*a, **k))
    np.testing.assert_allclose(solve_qp(h, g, rows, -wide, wide, 100), expected, atol=1e-12)
    assert calls == []
    tight = wide.copy()
    tight[6] = float(rows[0] @ free) - 0.1  # the free minimizer breaks row 0 by 0.1
    step = solve_qp(h, g, rows, -wide, tight, 100)
    assert calls == [1]
    assert rows[0] @ step == pytest.approx(tight[6], abs=1e-9)  # active at its bound


def test_the_halved_gauss_newton_problem_takes_the_full_problems_step():
    """H and g are J'J and J'r (half of the Gauss-Newton 2 J'J and 2 J'r, two passes fewer), with
    the regularization halved too: the step is the full-scale problem's, unconstrained and at
    a bound alike."""
    n = 5
    sqp = integrator(n)
    rng = np.random.default_rng(4)
    z, q = rng.normal(0.0, 0.3, 2 * n), np.tile([[2.0], [1.0]], (1, n))
    h, g, _, _ = sqp._gauss_newton(np.array([0.1, -0.2]), z, q)
    jac, r = sqp._jacobian, sqp._residuals
    full_h = 2.0 * jac.T @ jac + 2.0 * regularization(sqp, jac) * np.eye(2 * n)
    full_g = 2.0 * jac.T @ r
    np.testing.assert_allclose(h, 0.5 * full_h, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(g, 0.5 * full_g, rtol=1e-14, atol=1e-15)
    for bound in (np.inf, 0.05):
        lower, upper = np.full(2 * n, -bound), np.full(2 * n, bound)
        step = solve_qp(h, g, np.zeros((0, 2 * n)), lower, upper, 40)
        full = solve_qp(full_h, full_g, np.zeros((0, 2 * n)), lower, upper, 40)
        np.testing.assert_allclose(step, full, atol=1e-10)


def _condensed_free_step(sqp: CondensedSQP, x0, z, q) -> np.ndarray:
    h, g, _, _ = sqp._gauss_newton(x0, z, q)
    return np.linalg.solve(h, -g)


@pytest.mark.parametrize("controller", ["leader", "follower"])
def test_the_riccati_free_step_is_the_condensed_qps(controller, lemniscate, paper):
    """The Riccati recursion's step, on the robot's own nonlinear models at random controls and
    errors, is -(J'J + λI)⁻¹J'r of the condensed problem, and the states and cost it returns
    for z + Δ are the rollout's."""
    from control_helpers import settings

    from robot_agent.control import TABLE_I, FollowerMPC, LeaderMPC
    from robot_agent.geometry import follower_reference

    rng = np.random.default_rng(7)
    if controller == "leader":
        mpc = LeaderMPC(lemniscate, settings(horizon=20))
        mpc.reset((2.35, -0.05, 1.6), s_guess=0.0)
        error, reach, coefficients, _ = mpc._path_parameters((2.35, -0.05, 1.6), 0.3, 0.05)
        x0 = np.array([*error, 0.0])
        q = np.tile(np.concatenate([[0.05, 0.4, reach], coefficients])[:, None], (1, 20))
    else:
        mpc = FollowerMPC(settings(horizon=20, weights=TABLE_I["follower2"]))
        reference = follower_reference(lemniscate, paper, 2, 0.4 * 0.05 * np.arange(21), 0.4)
        x0 = np.array([0.05, -0.03, 0.1])
        q = np.vstack([np.full(20, 0.05), reference.u[:20], reference.omega[:20]])
    sqp = mpc.sqp
    free = np.full(sqp.n_z + len(sqp._a), np.inf)
    for _ in range(3):
        z = rng.normal(0.0, 0.2, sqp.n_z)
        x = x0 + rng.normal(0.0, 0.05, len(x0))
        linear = sqp.qp_step(x, z, q, -free, free)
        assert linear.trial_states is not None  # the free step was taken
        expected = _condensed_free_step(sqp, x, z, q)
        np.testing.assert_allclose(linear.step, expected, rtol=1e-8, atol=1e-10 * np.abs(expected).max())
        states, cost = sqp.rollout(x, z + linear.step, q)
        np.testing.assert_allclose(linear.trial_states, states, rtol=1e-12, atol=1e-14)
        assert linear.trial_cost == pytest.approx(cost, rel=1e-12)
        assert linear.cost == pytest.approx(sqp.rollout(x, z, q)[1], rel=1e-12)


def test_a_free_step_that_breaks_a_bound_goes_to_the_constrained_qp():
    """The integrator's free step breaks the bounds: the step is DAQP's on the condensed QP,
    at the bound, and without a trial rollout (the line search makes its own)."""
    n = 4
    sqp = integrator(n)
    x0, z, q = np.zeros(2), np.zeros(2 * n), np.tile([[2.0], [1.0]], (1, n))
    unbounded = sqp.qp_step(x0, z, q, np.full(2 * n, -np.inf), np.full(2 * n, np.inf))
    assert unbounded.trial_states is not None and np.abs(unbounded.step).max() > 0.3
    bound = np.full(2 * n, 0.3)
    linear = sqp.qp_step(x0, z, q, -bound, bound)
    assert linear.trial_states is None
    h, g, _, _ = sqp._gauss_newton(x0, z, q)
    np.testing.assert_allclose(linear.step, sqp.solve_qp(h, g, -bound, bound), atol=1e-12)
    assert np.abs(linear.step).max() == pytest.approx(0.3, abs=1e-9)


def test_a_free_step_with_a_nan_is_not_taken():
    """A NaN in the Riccati step (here from a NaN state) must not pass the compiled bounds check,
    whose maximum (C's fmax) drops NaN: the condensed QP is asked instead (its answer, or its
    failure, is then the solve's failure)."""
    n = 3
    sqp = integrator(n)
    free = np.full(2 * n, np.inf)
    try:
        linear = sqp.qp_step(np.array([np.nan, 0.0]), np.zeros(2 * n), np.ones((2, n)), -free, free)
    except QPFailure:
        return
    assert linear.trial_states is None
    result = solve(sqp, (np.nan, 0.0), (1.0, 1.0), free[:0], free[:0], -free, free)
    assert not result.ok
