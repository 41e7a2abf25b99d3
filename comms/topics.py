"""Zenoh key expressions of the fleet: the one place where topic names are spelled.

omni/<fleet>/leader/plan         LeaderPlan, published by the leader every cycle
omni/<fleet>/clock               queryable of the time master (ClockRequest -> ClockReply)
omni/<fleet>/robot/<id>/state    RobotState, published by each robot every cycle
omni/<fleet>/cmd                 Command: stop, resume, emergency stop (one robot or all)
"""

from __future__ import annotations

import re

_FLEET = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def _fleet(fleet: str) -> str:
    if not _FLEET.fullmatch(fleet):
        raise ValueError(f"fleet name {fleet!r}: use 1-64 letters, digits, '-' or '_'")
    return fleet


def leader_plan(fleet: str) -> str:
    return f"omni/{_fleet(fleet)}/leader/plan"


def clock(fleet: str) -> str:
    return f"omni/{_fleet(fleet)}/clock"


def robot_state(fleet: str, robot_id: int | None = None) -> str:
    """The state topic of one robot, or (``robot_id`` None) a wildcard over all of them."""
    return f"omni/{_fleet(fleet)}/robot/{'*' if robot_id is None else int(robot_id)}/state"


def command(fleet: str) -> str:
    return f"omni/{_fleet(fleet)}/cmd"
