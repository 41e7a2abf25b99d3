"""What the leader and follower NMPC share: warm start, constraints, fallbacks, statistics.

A controller is declared from :class:`MPCSettings`, built once (CasADi functions and the QP
solver), and then called every cycle. Each solve:

1. starts from the previous plan shifted by one step (primal and dual warm start);
2. runs the Gauss-Newton SQP of :mod:`sqp` (a Riccati step, the condensed QP when a limit is hit), δ a parameter;
3. accepts the result only when it is finite and feasible; otherwise it falls back to the
   previous plan shifted by one step, or to the terminal controller of eq. 14 when there is no
   usable previous plan. Both fallbacks are clamped into the constraints, so a failed solve
   never sends anything non-finite or infeasible to the motors;
4. counts fallbacks; after ``max_consecutive_failures`` failures in a row the status is
   ``unable_to_control`` and the caller (the safety supervisor) stops the robot.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robot_agent.control.limits import ControlConstraints
from robot_agent.control.settings import MPCSettings
from robot_agent.control.sqp import CondensedSQP

OPTIMAL = "optimal"
"""The SQP converged."""
ITERATION_LIMIT = "iteration_limit"
"""The SQP used all its iterations; the (feasible, improved) result is used, as in real-time iteration."""
FALLBACK_SHIFTED = "fallback_shifted"
"""The solve failed; the previous plan, shifted by one step, is used."""
FALLBACK_TERMINAL = "fallback_terminal"
"""The solve failed and no previous plan was usable; the terminal controller (eq. 14) is used."""
UNABLE_TO_CONTROL = "unable_to_control"
"""Too many failures in a row: the command is still safe, but the caller must stop the robot."""

_FEASIBILITY_TOLERANCE = 1e-6


@dataclass(frozen=True)
class SolverStats:
    """How one solve went.

    Attributes:
        status: one of the status constants of this module.
        iterations: SQP iterations of this solve.
        solve_time_s: wall time of the whole ``solve`` call, Python included [s].
        cost: the NMPC cost of the plan found (nan after a fallback).
        fallbacks: fallbacks since the controller was built.
        consecutive_failures: failed solves in a row, this one included.
    """

    status: str
    iterations: int
    solve_time_s: float
    cost: float
    fallbacks: int
    consecutive_failures: int


@dataclass(frozen=True)
class Solution:
    """The result of a solve.

    Attributes:
        command: the first control (u, v, ω) [m/s, m/s, rad/s] in the body frame: what to apply now.
        controls: the whole plan, shape (N, n_u): rows (u, v, ω) or (u, v, ω, ṡ).
        errors: predicted error states, shape (N + 1, 3), row 0 now (frame per controller).
        dt: the step length δ the plan was made for [s].
        stats: how the solve went.
    """

    command: NDArray
    controls: NDArray
    errors: NDArray
    dt: float
    stats: SolverStats

    @property
    def unable_to_control(self) -> bool:
        return self.stats.status == UNABLE_TO_CONTROL


class ModelPredictiveController:
    """Base of :class:`LeaderMPC` and :class:`FollowerMPC`; not used directly.

    Subclasses provide the model as callables of CasADi symbols (see :class:`CondensedSQP`).
    """

    def __init__(
        self,
        settings: MPCSettings,
        n_states: int,
        n_controls: int,
        n_parameters: int,
        step: Callable,
        stage_residual: Callable,
        terminal_residual: Callable,
        name: str,
    ) -> None:
        self.settings = settings
        self.n_controls = n_controls
        self.constraints = ControlConstraints(settings.limits, settings.wheel_matrix, settings.horizon, n_controls)
        self.sqp = CondensedSQP(
            n_states,
            n_controls,
            n_parameters,
            settings.horizon,
            step,
            stage_residual,
            terminal_residual,
            self.constraints.matrix,
            name,
        )
        self._plan: NDArray | None = None  # controls of the last plan used, flattened
        self.last_control = np.zeros(3)
        self.fallbacks = 0
        self.consecutive_failures = 0

    def forget_plan(self) -> None:
        """Drop the warm start (after a stop, a jump of the reference, a relocalization)."""
        self._plan = None

    def _shifted_plan(self) -> NDArray | None:
        if self._plan is None:
            return None
        m = self.n_controls
        return np.concatenate([self._plan[m:], self._plan[-m:]])

    def _optimize(
        self, x0: NDArray, parameters: NDArray, dt: float, terminal_command: Callable[[], NDArray]
    ) -> tuple[NDArray, NDArray, SolverStats]:
        """Run one solve from state ``x0`` with per-step ``parameters`` (n_q, N).

        Returns (plan (N, n_u), predicted states (N + 1, n_x), stats).
        """
        started = time.perf_counter()
        n, m = self.settings.horizon, self.n_controls
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"the step length δ must be a positive number of seconds, got {dt}")
        shifted = self._shifted_plan()
        guess = shifted if shifted is not None else np.tile(terminal_command(), n)
        lower, upper = self.constraints.bounds(dt, self.last_control)
        result = None
        # A NaN or an infinity anywhere makes the sum so (three numpy calls where six were).
        if math.isfinite(float(x0.sum()) + float(parameters.sum()) + float(guess.sum())):
            result = self.sqp.solve(
                x0,
                parameters,
                guess,
                lower,
                upper,
                self.constraints.lbx,
                self.constraints.ubx,
                self.settings.max_iterations if shifted is not None else self.settings.cold_start_iterations,
                self.settings.tolerance,
            )
        if result is not None and result.ok and result.violation <= _FEASIBILITY_TOLERANCE:
            plan, states, cost, iterations = result.z, result.states, result.cost, result.iterations
            status = OPTIMAL if result.converged else ITERATION_LIMIT
            self.consecutive_failures = 0
        else:
            self.fallbacks += 1
            self.consecutive_failures += 1
            iterations = 0 if result is None else result.iterations
            cost = float("nan")
            if shifted is not None and np.isfinite(shifted).all() and self.consecutive_failures < n:
                plan, status = shifted.copy(), FALLBACK_SHIFTED
            else:
                plan, status = np.tile(terminal_command(), n), FALLBACK_TERMINAL
            plan[:m] = self.constraints.clamp(plan[:m], self.last_control, dt)
            if self.consecutive_failures >= self.settings.max_consecutive_failures:
                status = UNABLE_TO_CONTROL
            states = (
                self.sqp.rollout(x0, plan, parameters)[0]
                if np.isfinite(x0).all() and np.isfinite(parameters).all()
                else np.full((n + 1, len(x0)), np.nan)
            )
        self._plan = plan
        self.last_control = plan[:3].copy()
        stats = SolverStats(
            status=status,
            iterations=iterations,
            solve_time_s=time.perf_counter() - started,
            cost=cost,
            fallbacks=self.fallbacks,
            consecutive_failures=self.consecutive_failures,
        )
        return plan.reshape(n, m), states, stats
