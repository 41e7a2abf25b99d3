"""The NMPC controllers of the paper, section IV.

* :class:`LeaderMPC`: path following with the virtual vehicle's rate ṡ in the cost (eq. 13).
* :class:`FollowerMPC`: tracking of the follower's own reference trajectory (eq. 15).

Both are built once from :class:`MPCSettings` (Table I defaults in :data:`TABLE_I`) and then
solved every cycle with the step length δ_k as a parameter; see :mod:`robot_agent.control.sqp`
for how, and :mod:`robot_agent.control.terminal` for eq. 14 and condition (12).
"""

from robot_agent.control.follower import FollowerMPC, FollowerSolution, tracking_error
from robot_agent.control.leader import LeaderMPC, LeaderSolution
from robot_agent.control.mpc import (
    FALLBACK_SHIFTED,
    FALLBACK_TERMINAL,
    ITERATION_LIMIT,
    OPTIMAL,
    UNABLE_TO_CONTROL,
    Solution,
    SolverStats,
)
from robot_agent.control.settings import TABLE_I, ControlLimitSettings, MPCSettings, TerminalGains, Weights

__all__ = [
    "FALLBACK_SHIFTED",
    "FALLBACK_TERMINAL",
    "ITERATION_LIMIT",
    "OPTIMAL",
    "TABLE_I",
    "UNABLE_TO_CONTROL",
    "ControlLimitSettings",
    "FollowerMPC",
    "FollowerSolution",
    "LeaderMPC",
    "LeaderSolution",
    "MPCSettings",
    "Solution",
    "SolverStats",
    "TerminalGains",
    "Weights",
    "tracking_error",
]
