"""Where a leader's plan puts the virtual vehicle at a later time: the one rule both roles read."""

from __future__ import annotations


def planned_arc(s: float, rates, dt: float, elapsed: float) -> float:
    """Arc length [m] ``elapsed`` [s] after a plan's s: ``rates`` (ṡ [m/s]) piecewise constant on
    steps of ``dt`` [s], the last one held beyond the horizon.

    The one rule by which both the leader's virtual vehicle (:mod:`robot_agent.control.leader`)
    and a follower's reconstruction (:func:`robot_agent.formation.reference.arc_at`) move, so the
    two agree; plain Python, so a plan check costs microseconds.
    """
    whole = min(int(elapsed / dt + 1e-9), len(rates) - 1)
    return s + sum(rates[:whole]) * dt + rates[whole] * (elapsed - whole * dt)
