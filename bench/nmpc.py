"""Closed-loop timing of the leader and follower NMPC against warm-started IPOPT, in one run.

    python bench/nmpc.py [--horizons 3,10,20,40] [--duration 20] [--json]

Each case runs a lockstep closed loop (the robot integrated exactly from the commands, δ = 0.05 s):
the leader from an offset of (+0.3 m, -0.3 m, 0.5 rad) onto the lemniscate, the follower 2
tracking the paper formation behind a simulated leader. The time of every ``solve`` call is
measured from Python, with everything a cycle does (errors, warm start, fallback checks).

The baseline solves the *same* problem (same single-shooting cost and linear constraints, built
from the controller's own CasADi functions) with IPOPT, exact Hessian, warm-started with the
previous primal and dual solution, through the same controller code. ``mean_error_m`` is the mean
lateral (leader) or position (follower) error after the first 5 s.

Prints one line per case, or with ``--json`` one JSON object per line with ``controller``,
``solver``, ``N``, ``median_ms``, ``p95_ms``, ``max_ms``, ``mean_error_m``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import _paths  # noqa: F401 (first: puts the repository on sys.path, keeps bench/can.py from shadowing python-can)
import casadi
import numpy as np

from drivers.kinematics import integrate_body_velocity, paper_layout
from robot_agent.config.formation_file import paper_formation
from robot_agent.control import TABLE_I, FollowerMPC, LeaderMPC, MPCSettings
from robot_agent.control.sqp import SQPResult
from robot_agent.geometry import Path, follower_reference

KINEMATICS = paper_layout(30.0, 0.185, 0.04)
DT = 0.05
U_O = 0.4


class IpoptBaseline:
    """Replaces a controller's SQP by IPOPT on the same problem, in multiple-shooting form.

    Same stage cost, model, terminal penalty and linear constraints as the controller (built
    from its own CasADi functions); the states are decision variables too, so IPOPT gets the
    sparse problem it is designed for, with exact second derivatives.
    """

    def __init__(self, controller) -> None:
        sqp = controller.sqp
        self.sqp = sqp
        n, nx, nu = sqp.horizon, sqp.nx, sqp.nu
        stage, terminal = sqp.stage_function, sqp.terminal_function
        n_q = stage.sparsity_in(2).size1()
        z = casadi.SX.sym("z", n * nu)
        states = casadi.SX.sym("X", nx, n + 1)
        x0 = casadi.SX.sym("x0", nx)
        q = casadi.SX.sym("q", n_q, n)
        cost, defects = 0, [states[:, 0] - x0]
        for k in range(n):
            x_next, stage_cost = stage(states[:, k], z[k * nu : (k + 1) * nu], q[:, k])
            cost += stage_cost
            defects.append(x_next - states[:, k + 1])
        r_terminal, _ = terminal(states[:, n])
        cost += casadi.sumsqr(r_terminal)
        self.constraints = controller.constraints
        a = casadi.DM(controller.constraints.matrix)
        g = casadi.vertcat(casadi.mtimes(a, z), *defects)
        self.n_a = a.size1()
        self.n_defects = g.size1() - self.n_a
        nlp = {"x": casadi.vertcat(z, casadi.vec(states)), "p": casadi.vertcat(x0, casadi.vec(q)), "f": cost, "g": g}
        options = {
            "print_time": False,
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                "tol": 1e-6,
                "warm_start_init_point": "yes",
                "warm_start_bound_push": 1e-9,
                "warm_start_mult_bound_push": 1e-9,
                "mu_init": 1e-4,
            },
        }
        self.solver = casadi.nlpsol("baseline", "ipopt", nlp, options)
        self.lam_g = None
        self.lam_x = None

    def solve(self, x0, q, z0, lower, upper, lbx, ubx, max_iterations, tolerance) -> SQPResult:
        states0, _ = self.sqp.rollout(x0, z0, q)
        n_x = states0.size
        arguments = {
            "x0": np.concatenate([z0, states0.ravel()]),
            "p": np.concatenate([x0, np.asarray(q).ravel(order="F")]),
            "lbg": np.concatenate([lower, np.zeros(self.n_defects)]),
            "ubg": np.concatenate([upper, np.zeros(self.n_defects)]),
            "lbx": np.concatenate([lbx, np.full(n_x, -np.inf)]),
            "ubx": np.concatenate([ubx, np.full(n_x, np.inf)]),
        }
        if self.lam_g is not None:
            arguments["lam_g0"] = self.lam_g
            arguments["lam_x0"] = self.lam_x
        out = self.solver(**arguments)
        self.lam_g, self.lam_x = out["lam_g"], out["lam_x"]
        z = np.asarray(out["x"]).ravel()[: len(z0)]
        states, cost = self.sqp.rollout(x0, z, q)
        ok = bool(self.solver.stats()["success"])
        iterations = int(self.solver.stats().get("iter_count", 0))
        violation = self.constraints.violation(z, lower, upper)  # the controller's check of its own SQP
        return SQPResult(z, states, cost, iterations, ok, ok, violation)


SETTLE_S = 5.0  # the tracking errors count from here on [s]: the first seconds close the start's offset


def settled_mean(errors: list[float]) -> float:
    """The mean of the errors after :data:`SETTLE_S` [m]; nan for a run no longer than that
    (``bench/agent.py`` times 5 s of solves and does not use the error)."""
    return float(np.mean(errors)) if errors else math.nan


def leader_case(horizon: int, duration: float, baseline: bool) -> tuple[list[float], float]:
    path = Path.lemniscate()
    mpc = LeaderMPC(path, MPCSettings(wheel_matrix=KINEMATICS.wheel_rows, horizon=horizon, weights=TABLE_I["leader"]))
    if baseline:
        mpc.sqp.solve = IpoptBaseline(mpc).solve
    frame = path.frame(0.0)
    tangent, normal = path.tangent(0.0), path.normal(0.0)
    pose = (
        float(frame.x) + 0.3 * tangent[0] - 0.3 * normal[0],
        float(frame.y) + 0.3 * tangent[1] - 0.3 * normal[1],
        float(frame.theta) + 0.5,
    )
    mpc.reset(pose, 0.0)
    times, errors, s_robot = [], [], 0.0
    for step in range(int(duration / DT)):
        solution = mpc.solve(pose, DT)
        times.append(solution.stats.solve_time_s)
        pose = integrate_body_velocity(pose, *solution.command, DT)
        projection = path.project(pose[:2], s_robot, 0.5)
        s_robot = projection.s
        if (step + 1) * DT > SETTLE_S:
            errors.append(abs(projection.lateral))
    return times, settled_mean(errors)


def follower_case(horizon: int, duration: float, baseline: bool) -> tuple[list[float], float]:
    path, formation = Path.lemniscate(), paper_formation()
    mpc = FollowerMPC(MPCSettings(wheel_matrix=KINEMATICS.wheel_rows, horizon=horizon, weights=TABLE_I["follower2"]))
    if baseline:
        mpc.sqp.solve = IpoptBaseline(mpc).solve
    start = follower_reference(path, formation, 2, 0.0, U_O)
    pose = (start.x + 0.2, start.y - 0.1, start.theta + 0.3)
    times, errors = [], []
    for step in range(int(duration / DT)):
        t = step * DT
        reference = follower_reference(path, formation, 2, U_O * (t + DT * np.arange(horizon + 1)), U_O)
        solution = mpc.solve(pose, reference, DT)
        times.append(solution.stats.solve_time_s)
        pose = integrate_body_velocity(pose, *solution.command, DT)
        now = follower_reference(path, formation, 2, U_O * (t + DT), U_O)
        if t + DT > SETTLE_S:
            errors.append(math.hypot(pose[0] - now.x, pose[1] - now.y))
    return times, settled_mean(errors)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--horizons", default="3,10,20,40", help="comma-separated N (default 3,10,20,40)")
    parser.add_argument("--duration", type=float, default=20.0, help="closed-loop time per case [s]")
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    args = parser.parse_args(argv)
    horizons = [int(value) for value in args.horizons.split(",")]
    for controller, case in (("leader", leader_case), ("follower", follower_case)):
        for horizon in horizons:
            for solver, baseline in (("gauss-newton-sqp+daqp", False), ("ipopt-warm", True)):
                started = time.perf_counter()
                times, error = case(horizon, args.duration, baseline)
                ms = np.asarray(times) * 1e3
                row = {
                    "controller": controller,
                    "solver": solver,
                    "N": horizon,
                    "median_ms": round(float(np.median(ms)), 4),
                    "p95_ms": round(float(np.percentile(ms, 95)), 4),
                    "max_ms": round(float(np.max(ms)), 4),
                    "mean_error_m": float(f"{error:.3g}"),
                }
                if args.json:
                    print(json.dumps(row), flush=True)
                else:
                    print(
                        f"{controller:8s} {solver:26s} N={horizon:<3d} median {row['median_ms']:7.3f} ms  "
                        f"p95 {row['p95_ms']:7.3f} ms  max {row['max_ms']:7.3f} ms  "
                        f"mean error {error * 1e3:7.3f} mm  ({time.perf_counter() - started:.1f} s)",
                        flush=True,
                    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
