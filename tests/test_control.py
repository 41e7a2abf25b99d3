"""Leader and follower NMPC in lockstep closed loops, and their failure handling."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from control_helpers import KINEMATICS, U_O, check_constraints, run_follower, run_leader, settings

from comms.messages import LeaderPlan
from robot_agent.control import (
    FALLBACK_SHIFTED,
    FALLBACK_TERMINAL,
    OPTIMAL,
    TABLE_I,
    UNABLE_TO_CONTROL,
    FollowerMPC,
    LeaderMPC,
)
from robot_agent.control.sqp import QPFailure
from robot_agent.formation.reference import arc_at
from robot_agent.geometry import follower_reference


def constant(dt):
    return lambda step: dt


def test_leader_converges_onto_the_lemniscate_and_holds_the_desired_speed(lemniscate):
    mpc = LeaderMPC(lemniscate, settings(weights=TABLE_I["leader"]))
    trace = run_leader(mpc, (0.3, -0.3, 0.5), duration=35.0, dts=constant(0.05))
    after_5s = trace.after(5.0, trace.error)
    assert np.max(after_5s) < 0.02, "lateral error < 2 cm within 5 s and staying"
    steady = trace.after(10.0, trace.progress_rate)
    assert np.all(np.abs(steady - U_O) < 0.01), (steady.min(), steady.max())
    assert check_constraints(mpc.constraints, trace) <= 1e-6
    assert all(status != FALLBACK_TERMINAL for status in trace.statuses)
    assert mpc.s > lemniscate.length  # more than a lap, through the figure-8 crossing twice


@pytest.mark.parametrize("horizon", [3, 20])
def test_leader_with_table_i_horizon_and_the_default(lemniscate, horizon):
    mpc = LeaderMPC(lemniscate, settings(horizon=horizon))
    trace = run_leader(mpc, (0.3, -0.3, 0.5), duration=15.0, dts=constant(0.07))
    assert np.max(trace.after(8.0, trace.error)) < 0.02
    assert check_constraints(mpc.constraints, trace) <= 1e-6


def test_leader_converges_with_a_different_delta_every_step(lemniscate):
    rng = np.random.default_rng(7)
    dts = rng.uniform(0.02, 0.08, size=2000)
    mpc = LeaderMPC(lemniscate, settings())
    trace = run_leader(mpc, (0.3, -0.3, 0.5), duration=20.0, dts=lambda step: float(dts[step]))
    assert np.max(trace.after(5.0, trace.error)) < 0.02
    assert check_constraints(mpc.constraints, trace) <= 1e-6
    assert abs(float(np.mean(trace.after(10.0, trace.progress_rate))) - U_O) < 0.01


def test_leader_respects_tight_limits(lemniscate):
    """With a low speed limit and a slow wheel ramp the constraints are active, and hold."""
    from robot_agent.control import ControlLimitSettings

    limits = ControlLimitSettings(max_speed=0.45, max_wheel_acceleration=20.0, max_yaw_rate=1.0)
    mpc = LeaderMPC(lemniscate, settings(limits=limits))
    trace = run_leader(mpc, (0.5, 0.5, 1.0), duration=12.0, dts=constant(0.05))
    assert check_constraints(mpc.constraints, trace) <= 1e-6
    speeds = [math.hypot(c[0], c[1]) for c in trace.commands]
    assert max(speeds) > 0.4, "the speed limit was approached"
    assert np.max(trace.after(8.0, trace.error)) < 0.02


@pytest.mark.parametrize("follower", [1, 2])
def test_follower_tracks_the_paper_formation_through_both_transitions(lemniscate, paper, follower):
    mpc = FollowerMPC(settings(weights=TABLE_I[f"follower{follower}"]))
    trace = run_follower(mpc, lemniscate, paper, follower, duration=45.0, dts=constant(0.05))
    assert np.max(trace.after(5.0, trace.error)) < 0.02
    assert check_constraints(mpc.constraints, trace) <= 1e-6


def test_follower_with_changing_delta_and_short_horizon(lemniscate, paper):
    rng = np.random.default_rng(3)
    dts = rng.uniform(0.02, 0.08, size=3000)
    for horizon in (3, 20):
        mpc = FollowerMPC(settings(horizon=horizon, weights=TABLE_I["follower2"]))
        trace = run_follower(mpc, lemniscate, paper, 2, duration=25.0, dts=lambda step: float(dts[step]))
        assert np.max(trace.after(8.0, trace.error)) < 0.02, horizon
        assert check_constraints(mpc.constraints, trace) <= 1e-6


def test_leader_solution_carries_the_plan_to_broadcast(lemniscate):
    mpc = LeaderMPC(lemniscate, settings())
    pose = (2.3, 0.0, math.pi / 2)
    mpc.reset(pose, s_guess=0.0)
    solution = mpc.solve(pose, 0.05)
    assert solution.s == pytest.approx(0.0, abs=1e-9)
    assert solution.s_dot.shape == (20,)
    assert np.all((solution.s_dot >= 0.0) & (solution.s_dot <= mpc.settings.limits.max_path_rate))
    assert solution.path_s.shape == (21,)
    np.testing.assert_allclose(np.diff(solution.path_s), solution.s_dot * 0.05, atol=1e-12)
    assert mpc.s == pytest.approx(solution.s_dot[0] * 0.05)
    poses = mpc.predicted_poses(solution)
    assert poses.shape == (21, 3)
    np.testing.assert_allclose(poses[0], pose, atol=1e-9)
    assert solution.stats.iterations >= 1 and solution.stats.solve_time_s > 0.0


def test_follower_predicted_poses_start_at_the_robot(lemniscate, paper):
    mpc = FollowerMPC(settings())
    reference = follower_reference(lemniscate, paper, 1, U_O * 0.05 * np.arange(21), U_O)
    pose = (float(reference.x[0]) + 0.1, float(reference.y[0]), float(reference.theta[0]))
    solution = mpc.solve(pose, reference, 0.05)
    np.testing.assert_allclose(mpc.predicted_poses(solution, reference)[0], pose, atol=1e-9)
    with pytest.raises(ValueError, match="N \\+ 1"):
        mpc.solve(pose, follower_reference(lemniscate, paper, 1, np.zeros(5), U_O), 0.05)


def failing(*_args, **_kwargs):
    raise QPFailure("injected")


def nan_step(sqp):
    """A QP step that comes back NaN: the real one's, with its step replaced."""
    real = sqp.qp_step

    def step(*args):
        return dataclasses.replace(real(*args), step=np.full(sqp.n_z, np.nan))

    return step


@pytest.mark.parametrize("fault", [lambda _sqp: failing, nan_step])
def test_a_failing_solver_never_reaches_the_motors(lemniscate, monkeypatch, fault):
    mpc = LeaderMPC(lemniscate, settings(max_consecutive_failures=4))
    pose = (2.35, -0.05, math.pi / 2 + 0.1)
    mpc.reset(pose, s_guess=0.0)
    first = mpc.solve(pose, 0.05)
    assert first.stats.status == OPTIMAL or first.stats.status.startswith("iteration")
    monkeypatch.setattr(mpc.sqp, "qp_step", fault(mpc.sqp))
    statuses = []
    for _ in range(6):
        solution = mpc.solve(pose, 0.05)
        assert np.all(np.isfinite(solution.command)) and np.all(np.isfinite(solution.controls))
        wheels = KINEMATICS.wheel_speeds(*solution.command)
        assert np.max(np.abs(wheels)) <= mpc.settings.limits.max_wheel_speed + 1e-9
        statuses.append(solution.stats.status)
    assert statuses[0] == FALLBACK_SHIFTED
    assert statuses[3:] == [UNABLE_TO_CONTROL] * 3
    assert solution.unable_to_control and solution.stats.fallbacks == 6
    monkeypatch.undo()
    recovered = mpc.solve(pose, 0.05)
    assert recovered.stats.consecutive_failures == 0 and not recovered.unable_to_control


def test_the_terminal_controller_takes_over_without_a_previous_plan(lemniscate, monkeypatch):
    mpc = LeaderMPC(lemniscate, settings())
    pose = (2.4, 0.0, math.pi / 2)  # 0.1 m right of the path, which heads +y at s = 0
    mpc.reset(pose, s_guess=0.0)
    assert mpc.errors(pose)[1] == pytest.approx(-0.1)
    monkeypatch.setattr(mpc.sqp, "qp_step", failing)
    solution = mpc.solve(pose, 0.05)
    assert solution.stats.status == FALLBACK_TERMINAL
    u, v, _ = solution.command
    # Eq. 14: u_e2 = -β y_e, so the robot moves left (v > 0) while it moves on along the path
    # (u > 0); the wheel ramp from standstill scales the command down without turning it.
    assert u > 0.0 and v > 0.0
    assert v / u == pytest.approx(2.0 * 0.1 / U_O, rel=1e-6)


def test_non_finite_pose_falls_back_without_raising(lemniscate):
    mpc = LeaderMPC(lemniscate, settings())
    mpc.reset((2.3, 0.0, math.pi / 2), 0.0)
    solution = mpc.solve((2.3, 0.0, math.pi / 2), 0.05)
    bad = mpc.solve((math.nan, 0.0, 0.0), 0.05)
    assert bad.stats.status in (FALLBACK_SHIFTED, FALLBACK_TERMINAL)
    assert np.all(np.isfinite(bad.command))
    assert solution.stats.status not in (FALLBACK_SHIFTED, FALLBACK_TERMINAL)


def test_misuse_is_a_clear_error(lemniscate):
    mpc = LeaderMPC(lemniscate, settings())
    with pytest.raises(RuntimeError, match="reset"):
        mpc.solve((0.0, 0.0, 0.0), 0.05)
    mpc.reset((2.3, 0.0, math.pi / 2), 0.0)
    with pytest.raises(ValueError, match="step length"):
        mpc.solve((2.3, 0.0, math.pi / 2), 0.0)
    with pytest.raises(ValueError, match="desired speed"):
        mpc.solve((2.3, 0.0, math.pi / 2), 0.05, desired_speed=5.0)


def test_changing_delta_never_rebuilds_or_recompiles(lemniscate, monkeypatch):
    import casadi

    from robot_agent.control import compiled

    mpc = LeaderMPC(lemniscate, settings())
    pose = (2.3, 0.0, math.pi / 2)
    mpc.reset(pose, 0.0)

    def forbidden(*_args, **_kwargs):
        raise AssertionError("something was rebuilt during a solve")

    monkeypatch.setattr(compiled, "native", forbidden)
    monkeypatch.setattr(casadi, "Function", forbidden)
    monkeypatch.setattr(casadi.CodeGenerator, "generate", forbidden)
    for dt in (0.02, 0.08, 0.035, 0.05):
        assert mpc.solve(pose, dt).stats.status in (OPTIMAL, "iteration_limit")


def test_without_compiled_code_the_plans_are_the_same(lemniscate, monkeypatch):
    """CasADi's own evaluation (no C compiler) behind the same interface: the same plans."""
    from drivers.kinematics import integrate_body_velocity

    compiled = LeaderMPC(lemniscate, settings(horizon=10))
    monkeypatch.setenv("OMNIFORMATION_NO_CODEGEN", "1")
    evaluated = LeaderMPC(lemniscate, settings(horizon=10))
    assert compiled.sqp._linearize.compiled and not evaluated.sqp._linearize.compiled
    plans = []
    for mpc in (compiled, evaluated):
        pose = (lemniscate.frame(0.0).x + 0.2, lemniscate.frame(0.0).y - 0.1, 1.2)
        mpc.reset(pose, 0.0)
        commands = []
        for _ in range(5):  # several solves: buffers and views reused from one call to the next
            solution = mpc.solve(pose, 0.05)
            commands.append(solution.controls)
            pose = integrate_body_velocity(pose, *solution.command, 0.05)
        plans.append(np.array(commands))
    assert np.allclose(plans[0], plans[1], atol=1e-9)


def plan_of(solution, stamp: float) -> LeaderPlan:
    """What the leader broadcasts for ``solution`` (the fields a follower's arc_at reads)."""
    return LeaderPlan(
        version=1, fleet="lab", sender=0, incarnation=1, seq=1, stamp=stamp, s=solution.s,
        s_dot=[float(v) for v in solution.s_dot], dt=solution.dt, pose=(0.0, 0.0, 0.0), formation_version=1,
    )  # fmt: skip


def test_the_virtual_vehicle_moves_with_the_clock_the_plans_are_stamped_with(lemniscate):
    """s at a solve is the last solve's s moved on along its plan for the
    time since, exactly as a follower extrapolates that plan (arc_at); an overrun (75 ms for a
    50 ms step) then moves s by 75 ms of ṡ, not 50. A stall of the leader's process (150 ms,
    as a whole-machine pause did in a 10-minute omni-sim run) moves it as far as the followers
    went meanwhile: it used to stop at three steps, and the followers' references jumped back
    by 3 cm when its plans resumed. A gap longer than max_gap_s (the plan timeout: the
    followers hold) moves s by that bound."""
    mpc = LeaderMPC(lemniscate, settings(), max_gap_s=0.5)
    pose = (2.3, 0.0, math.pi / 2)
    mpc.reset(pose, s_guess=0.0)
    first = mpc.solve(pose, 0.05, now=100.0)
    assert first.s_dot[0] > 0.1
    overrun = mpc.solve(pose, 0.05, now=100.075)
    assert overrun.s == pytest.approx(arc_at(plan_of(first, 100.0), 100.075), abs=1e-12)
    paused = mpc.solve(pose, 0.05, now=100.225)
    assert paused.s == pytest.approx(arc_at(plan_of(overrun, 100.075), 100.225), abs=1e-12)
    stalled = mpc.solve(pose, 0.05, now=160.0)
    assert stalled.s == pytest.approx(arc_at(plan_of(paused, 100.225), 100.725), abs=1e-12)
    early = mpc.solve(pose, 0.05, now=150.0)  # a clock that stepped back never moves s back
    assert early.s == pytest.approx(stalled.s, abs=1e-12)
    with pytest.raises(ValueError, match="max_gap_s"):
        LeaderMPC(lemniscate, settings(), max_gap_s=0.0)
    # A hold is not a stall: paused 20 ms after a solve, s waits there however long it lasts.
    moving = mpc.solve(pose, 0.05, now=200.0)
    mpc.pause(200.02)
    resumed = mpc.solve(pose, 0.05, now=230.0)
    assert resumed.s == pytest.approx(moving.s + moving.s_dot[0] * 0.02, abs=1e-12)
    with pytest.raises(ValueError, match="finite"):
        mpc.solve(pose, 0.05, now=math.nan)
    # Without times (benches and the tests above), one step of δ per solve, as before.
    mpc.reset(pose, s_guess=0.0)
    untimed = mpc.solve(pose, 0.05)
    assert mpc.solve(pose, 0.05).s == pytest.approx(untimed.s + untimed.s_dot[0] * 0.05, abs=1e-12)


@pytest.mark.parametrize("closed", [True, False])
def test_the_leaders_path_window_is_the_paths_own_numbers(lemniscate, closed):
    """The C call that gives the leader its errors and the curvature's fit (one a cycle) agrees
    with the path's numpy evaluation: eq. 2's errors at s, and the fit of k at its nodes over the
    horizon's reach, around a closed path and beyond both ends of an open one (straight on)."""
    from robot_agent.geometry import Path
    from robot_agent.geometry.angles import wrap_angle

    path = lemniscate if closed else Path.from_waypoints([(0.0, 0.0), (2.0, 0.5), (4.0, -0.5), (6.0, 0.0)], False)
    mpc = LeaderMPC(path, settings(horizon=20))
    rng = np.random.default_rng(11)
    for _ in range(40):
        s = float(rng.uniform(-3.0, path.length + 3.0))
        pose = (float(rng.uniform(-3.0, 7.0)), float(rng.uniform(-2.0, 2.0)), float(rng.uniform(-4.0, 4.0)))
        dt = float(rng.uniform(0.01, 0.1))
        errors, reach, coefficients, frame = mpc._path_parameters(pose, s, dt)
        at = path.frame(s)
        c, sn = math.cos(float(at.theta)), math.sin(float(at.theta))
        dx, dy = pose[0] - float(at.x), pose[1] - float(at.y)
        expected = (c * dx + sn * dy, -sn * dx + c * dy, wrap_angle(pose[2] - float(at.theta)))
        np.testing.assert_allclose(errors, expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(frame, (at.x, at.y, at.theta, at.kappa), rtol=0, atol=1e-12)
        assert reach == pytest.approx(mpc.settings.limits.max_path_rate * 20 * dt)
        fit = mpc._fit @ path.curvature(s + reach * mpc._fit_nodes)
        np.testing.assert_allclose(coefficients, fit, rtol=0, atol=1e-10)


def test_the_bounds_are_the_limits_of_each_step_and_of_the_first_from_the_last_control():
    """lba ≤ A z ≤ uba, per step: wheel speeds and the speed polygon within their static limits,
    and the wheel steps within ±a_max δ, the first from the wheels' speeds of the last control."""
    from robot_agent.control.limits import ControlConstraints

    limits = settings().limits
    constraints = ControlConstraints(limits, KINEMATICS.wheel_rows, 5, 4)
    wheels, per_step = len(constraints.wheel), constraints.rows_per_step
    for dt, last in [(0.05, (0.1, -0.2, 0.3)), (0.021, (0.0, 0.0, 0.0)), (0.08, (-0.3, 0.1, -1.0))]:
        lower, upper = constraints.bounds(dt, np.array(last))
        static = np.concatenate(
            [np.full(wheels, limits.max_wheel_speed), np.full(per_step - 2 * wheels, constraints.polygon_bound)]
        )
        expected_upper = np.tile(np.concatenate([static, np.full(wheels, limits.max_wheel_acceleration * dt)]), 5)
        expected_lower = -expected_upper
        first = constraints.wheel @ np.array(last)
        expected_upper[per_step - wheels : per_step] += first
        expected_lower[per_step - wheels : per_step] += first
        np.testing.assert_allclose(upper, expected_upper, rtol=0, atol=1e-12)
        np.testing.assert_allclose(lower, expected_lower, rtol=0, atol=1e-12)
