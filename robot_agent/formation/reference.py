"""A follower's reference from the leader's plans (paper, section IV-B).

The leader broadcasts, stamped on the fleet clock: s_k, the optimal ṡ sequence on its own δ
grid and δ_k. A follower reconstructs the leader's reference point C at any fleet time t:

    s_c(t) = s_k + Σ_j ṡ_j · |[stamp + j δ, stamp + (j+1) δ] ∩ [stamp, t]|,

ṡ piecewise constant on the leader's grid; beyond the leader's horizon the last ṡ is held. The
*age* of the plan (t - stamp) is compensated by construction; a lost packet just means the
newest plan is older. A plan older than ``timeout`` (default 0.5 s), or one with a negative age,
means the leader is lost and the follower must stop safely. The follower's own reference
trajectory on its own δ grid then comes from the geometry (eqs. 1-5,
:func:`robot_agent.geometry.follower_reference`).

A plan is taken only when it fits the fleet (:class:`PlanLimits`; the receiver already checked
that it decodes and comes from the leader, in order), whatever its incarnation: stamped at most
``max_future`` ahead of this follower's fleet clock and at most ``timeout`` behind it, δ within
the fleet's bounds, 0 ≤ ṡ ≤ 1.05 ṡ_max, the follower's own formation version, and on an open
path an s within its ends. From the same leader incarnation it must also have a newer stamp and
an s that continues the previous plan (within what ṡ_max allows over the time between them),
unless the leader fell silent (no plan taken for ``timeout``) and an operator's resume came
since: then it is followed wherever it goes on (a new run from the path's start, after the fleet
was driven home: ``omni-fleet home``).

A plan of a new incarnation (the leader restarted, or a forger) replaces the leader only once the
live incarnation has gone silent (no plan taken for ``timeout`` on this computer's monotonic
clock: fleet time may itself restart with the leader), and only where the leader was left: its
s within :data:`RESTART_M` of the last plan's (a leader does not move while its agent is down),
or anywhere after an operator's resume (:meth:`ReferenceEstimator.confirm_restart`). The old
incarnation's plans are refused from then on. Refusals are counted by reason and returned, so
that the receiver does not count a refused plan for the sender's order; nothing raises into the
loop: :meth:`ReferenceEstimator.reference` returns None (and counts it) where the geometry fails.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comms.messages import LeaderPlan
from robot_agent.config.robot import FleetNetwork
from robot_agent.geometry import FollowerReference, Formation, Path, _kernels
from robot_agent.geometry.follower_reference import follower_reference_along
from robot_agent.geometry.planned_arc import planned_arc

log = logging.getLogger(__name__)

RATE_TOLERANCE = 1.05  # plans may exceed ṡ_max by 5 % (rounding, a leader's own slack)
CONTINUITY_M = 0.05  # s may differ from the previous plan's prediction by this, plus ṡ_max · gap
RESTART_M = 0.3  # a new incarnation's s may differ this much from where the old one was left [m]


@dataclass(frozen=True)
class LeaderMotion:
    """s_c and ṡ of the leader's reference point at fleet times t, from one plan."""

    s: NDArray
    s_dot: NDArray


def arc_at(plan: LeaderPlan, t: float) -> float:
    """C's arc length [m] at one fleet time ``t`` [s]: :func:`leader_motion` for a scalar, in plain
    Python (a plan check costs microseconds, not numpy's tens), by the
    rule the leader's own virtual vehicle follows (:func:`planned_arc`)."""
    return planned_arc(plan.s, plan.s_dot, plan.dt, max(t - plan.stamp, 0.0))


def leader_motion(plan: LeaderPlan, t: ArrayLike) -> LeaderMotion:
    """C's arc length [m] and rate [m/s] at fleet times ``t`` [s], integrating the plan's ṡ."""
    t = np.asarray(t, dtype=float)
    rates = np.asarray(plan.s_dot, dtype=float)
    elapsed = np.maximum(t - plan.stamp, 0.0)
    step = elapsed / plan.dt
    # 1e-9 of a step: a time on a grid line belongs to the interval it starts (10.1 - 10.0 is
    # 0.0999… in floating point, which would otherwise land in the previous interval).
    index = np.clip(np.floor(step + 1e-9), 0, len(rates) - 1).astype(int)
    cumulative = np.concatenate([[0.0], np.cumsum(rates * plan.dt)])
    s = plan.s + cumulative[index] + rates[index] * (elapsed - index * plan.dt)
    return LeaderMotion(s=s, s_dot=rates[index])


@dataclass(frozen=True)
class PlanLimits:
    """What a plan must fit (the fleet file's ``[network]`` and the formation in use).

    Attributes:
        max_path_rate: the fleet's ṡ_max [m/s].
        min_period, max_period: the δ a plan may have [s].
        max_future: the furthest a plan's stamp may be ahead of this follower's fleet clock [s].
        formation_version: the version of the formation this follower uses.
    """

    max_path_rate: float = 0.8
    min_period: float = 0.005
    max_period: float = 1.0
    max_future: float = 0.2
    formation_version: int = 1

    @staticmethod
    def of(network: FleetNetwork, formation_version: int) -> PlanLimits:
        """The limits of the fleet file's ``[network]`` for a follower using ``formation_version``."""
        return PlanLimits(
            network.max_path_rate, network.min_period, network.max_period, network.max_future, formation_version
        )


class ReferenceEstimator:
    """The newest acceptable plan, its age, and the follower's reference trajectory from it."""

    def __init__(
        self,
        path: Path,
        formation: Formation,
        follower_id: int,
        timeout: float = 0.5,
        limits: PlanLimits | None = None,
    ) -> None:
        if not timeout > 0.0:
            raise ValueError("the plan timeout must be > 0 s")
        self.path, self.formation, self.follower_id, self.timeout = path, formation, follower_id, timeout
        self.limits = limits if limits is not None else PlanLimits(formation_version=formation.version)
        self.plan: LeaderPlan | None = None
        self.plans = 0
        self.refused: Counter[str] = Counter()
        self.problem: str | None = None  # why the last plan was refused (None once one is taken)
        self.failures = 0  # references that could not be computed
        self.retired: set[int] = set()  # incarnations of the leader that were replaced
        self._taken_at = -math.inf  # monotonic time of the newest plan taken [s]
        self._restart_confirmed = False  # an operator's resume lets a new incarnation on anywhere
        self._rates: NDArray = np.zeros(1)  # the ṡ of the plan last referenced, as floats
        self._rates_of: LeaderPlan | None = None

    @property
    def stale(self) -> int:
        return self.refused["stale"]

    def confirm_restart(self) -> None:
        """An operator resumed the fleet: the leader's next incarnation is taken wherever it
        starts (once the live one is silent), as a robot carried elsewhere while it was down."""
        self._restart_confirmed = True

    def offer(self, plan: LeaderPlan, now: float, local: float | None = None) -> str | None:
        """Take ``plan`` if it fits (see the module docstring); returns why not (None: taken).
        ``now`` is this follower's fleet time when the plan arrived, ``local`` its monotonic
        time [s] (default: now)."""
        local = time.monotonic() if local is None else local
        reason = self._check(plan, now, local)
        if reason is None:
            if self.plan is not None and self.plan.incarnation != plan.incarnation:
                self.retired.add(self.plan.incarnation)
                self._restart_confirmed = False
                log.warning("the leader restarted (a new incarnation): following it")
            self.plan, self.problem, self._taken_at = plan, None, local
            self.plans += 1
            return None
        kind = reason.split(":")[0]
        if kind != "stale":
            if self.refused[kind] == 0:
                log.warning("leader plan refused: %s", reason)
            self.problem = reason
        self.refused[kind] += 1
        return reason

    def _check(self, plan: LeaderPlan, now: float, local: float) -> str | None:
        limits = self.limits
        if plan.incarnation in self.retired:
            return "old incarnation: the leader restarted since"
        if plan.stamp > now + limits.max_future:
            return f"from the future: stamped {plan.stamp - now:+.3f} s ahead of this robot's fleet clock"
        if now - plan.stamp > self.timeout:
            return f"stale: {now - plan.stamp:.3f} s old"
        if not limits.min_period <= plan.dt <= limits.max_period:
            return f"period: dt = {plan.dt:g} s outside the fleet's [{limits.min_period:g}, {limits.max_period:g}] s"
        fastest = max(plan.s_dot)
        if fastest > RATE_TOLERANCE * limits.max_path_rate:
            return f"rate: s_dot up to {fastest:g} m/s, the fleet's max_path_rate is {limits.max_path_rate:g} m/s"
        if plan.formation_version != limits.formation_version:
            return (
                f"formation version: the leader uses version {plan.formation_version}, this robot "
                f"version {limits.formation_version}: holding until they agree"
            )
        path = self.path
        if path is not None and not path.closed and not -CONTINUITY_M <= plan.s <= path.length + CONTINUITY_M:
            return f"off the path: s = {plan.s:.3f} m, the path runs from 0 to {path.length:.3f} m"
        previous = self.plan
        if previous is None:
            return None  # the first plan
        if previous.incarnation != plan.incarnation:
            return self._restart_problem(previous, plan, local)
        if plan.stamp <= previous.stamp:
            return "stale: not newer than the last plan"
        expected = arc_at(previous, plan.stamp)
        allowed = CONTINUITY_M + RATE_TOLERANCE * limits.max_path_rate * (plan.stamp - previous.stamp)
        if abs(plan.s - expected) > allowed:
            if self._restart_confirmed and local - self._taken_at > self.timeout:
                log.warning("the leader goes on at s = %.3f m after a pause and an operator's resume", plan.s)
                self._restart_confirmed = False
                return None
            return f"discontinuous: s = {plan.s:.3f} m where the last plan leads to {expected:.3f} m"
        return None

    def _restart_problem(self, previous: LeaderPlan, plan: LeaderPlan, local: float) -> str | None:
        """Why a plan of a new incarnation may not replace the live one (None: it may)."""
        silent = local - self._taken_at
        if silent <= self.timeout:
            return f"new incarnation while the leader's is heard ({silent:.3f} s ago): refused"
        offset = plan.s - previous.s
        if self.path is not None and self.path.closed:  # laps: the distance along the loop
            offset = (offset + self.path.length / 2.0) % self.path.length - self.path.length / 2.0
        if abs(offset) > RESTART_M and not self._restart_confirmed:
            return (
                f"new incarnation at s = {plan.s:.3f} m, the leader was left at {previous.s:.3f} m: "
                "waiting for an operator's resume"
            )
        return None

    def update(self, plan: LeaderPlan) -> bool:
        """Take a plan at the time it says it was sent (tests and tools; the agent uses :meth:`offer`)."""
        return self.offer(plan, plan.stamp, local=plan.stamp) is None

    def age(self, now: float) -> float:
        """How old the newest plan is at fleet time ``now`` [s] (inf without a plan)."""
        return float("inf") if self.plan is None else now - self.plan.stamp

    def leader_lost(self, now: float) -> bool:
        """No plan, one older than the timeout, or one from the future: never fresh."""
        age = self.age(now)
        return not 0.0 <= age <= self.timeout

    def s_c(self, t: ArrayLike) -> NDArray:
        """The leader's reference arc length at fleet times ``t``; requires a plan."""
        if self.plan is None:
            raise RuntimeError("no leader plan received yet")
        return leader_motion(self.plan, t).s

    def reference(self, now: float, dt: float, steps: int) -> FollowerReference | None:
        """This follower's reference at fleet times now + j·dt, j = 0 … steps (eqs. 4-5); None
        (counted in ``failures``) without a plan or where the geometry cannot give one."""
        plan = self.plan
        if plan is None:
            return None
        try:
            # Both steps in C (robot_agent/geometry/_kernels.c): leader_motion and
            # follower_reference's arithmetic, without their sixty numpy calls a cycle.
            if self._rates_of is not plan:
                self._rates, self._rates_of = np.asarray(plan.s_dot, dtype=float), plan
            s_c, s_dot = np.empty(steps + 1), np.empty(steps + 1)
            _kernels.leader_motion(now, dt, plan.stamp, plan.s, plan.dt, self._rates, s_c, s_dot)
            reference, finite = follower_reference_along(self.path, self.formation, self.follower_id, s_c, s_dot)
        except Exception as exc:  # never into the loop: the caller holds
            self.failures += 1
            log.warning("no reference from the leader's plan: %s", exc)
            return None
        if not finite:
            self.failures += 1
            return None
        return reference
