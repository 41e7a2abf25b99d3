"""A follower's reference from the leader's plans (paper, section IV-B).

The leader broadcasts, stamped on the fleet clock: s_k, the optimal ṡ sequence on its own δ
grid and δ_k. A follower reconstructs the leader's reference point C at any fleet time t:

    s_c(t) = s_k + Σ_j ṡ_j · |[stamp + j δ, stamp + (j+1) δ] ∩ [stamp, t]|,

ṡ piecewise constant on the leader's grid; beyond the leader's horizon the last ṡ is held. The
*age* of the plan (t - stamp) is compensated by construction; a lost packet just means the
newest plan is older. A plan older than ``timeout`` (default 0.5 s) means the leader is lost and
the follower must stop safely. The follower's own reference trajectory on its own δ grid then
comes from the geometry (eqs. 1-5, :func:`robot_agent.geometry.follower_reference`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comms.messages import LeaderPlan
from robot_agent.geometry import FollowerReference, Formation, Path, follower_reference


@dataclass(frozen=True)
class LeaderMotion:
    """s_c and ṡ of the leader's reference point at fleet times t, from one plan."""

    s: NDArray
    s_dot: NDArray


def leader_motion(plan: LeaderPlan, t: ArrayLike) -> LeaderMotion:
    """C's arc length [m] and rate [m/s] at fleet times ``t`` [s], integrating the plan's ṡ."""
    t = np.asarray(t, dtype=float)
    rates = np.asarray(plan.s_dot, dtype=float)
    elapsed = np.maximum(t - plan.stamp, 0.0)
    step = elapsed / plan.dt
    # 1e-9 of a step: a time on a grid line belongs to the interval it starts (10.1 - 10.0 is
    # 0.0999… in floating point, which would otherwise land in the previous interval).
    index = np.minimum(np.floor(step + 1e-9).astype(int), len(rates) - 1)
    cumulative = np.concatenate([[0.0], np.cumsum(rates * plan.dt)])
    s = plan.s + cumulative[index] + rates[index] * (elapsed - index * plan.dt)
    return LeaderMotion(s=s, s_dot=rates[index])


class ReferenceEstimator:
    """The newest plan, its age, and the follower's reference trajectory from it."""

    def __init__(self, path: Path, formation: Formation, follower_id: int, timeout: float = 0.5) -> None:
        if not timeout > 0.0:
            raise ValueError("the plan timeout must be > 0 s")
        self.path, self.formation, self.follower_id, self.timeout = path, formation, follower_id, timeout
        self.plan: LeaderPlan | None = None
        self.plans = 0
        self.stale = 0

    def update(self, plan: LeaderPlan) -> bool:
        """Take a plan (already validated and ordered); an older stamp than the newest is ignored."""
        if self.plan is not None and plan.stamp <= self.plan.stamp:
            self.stale += 1
            return False
        self.plan = plan
        self.plans += 1
        return True

    def age(self, now: float) -> float:
        """How old the newest plan is at fleet time ``now`` [s] (inf without a plan)."""
        return float("inf") if self.plan is None else now - self.plan.stamp

    def leader_lost(self, now: float) -> bool:
        return self.age(now) > self.timeout

    def s_c(self, t: ArrayLike) -> NDArray:
        """The leader's reference arc length at fleet times ``t``; requires a plan."""
        if self.plan is None:
            raise RuntimeError("no leader plan received yet")
        return leader_motion(self.plan, t).s

    def reference(self, now: float, dt: float, steps: int) -> FollowerReference:
        """This follower's reference at fleet times now + j·dt, j = 0 … steps (eqs. 4-5)."""
        if self.plan is None:
            raise RuntimeError("no leader plan received yet")
        motion = leader_motion(self.plan, now + dt * np.arange(steps + 1))
        return follower_reference(self.path, self.formation, self.follower_id, motion.s, motion.s_dot)
