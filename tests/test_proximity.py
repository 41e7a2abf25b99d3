"""The proximity guard (pure logic): no motion closes on a robot that stands."""

from __future__ import annotations

import math

import pytest

from comms.messages import SCHEMA_VERSION, RobotState
from robot_agent.safety.proximity import ProximityGuard, ProximitySettings

SETTINGS = ProximitySettings(robot_radius=0.25, clearance=0.1)


def state(sender: int, x: float, y: float, safety_state: str = "running") -> RobotState:
    return RobotState(
        version=SCHEMA_VERSION, fleet="lab", sender=sender, incarnation=1, seq=1, stamp=1.0, role="follower",
        pose=(x, y, 0.0), reference=(x, y, 0.0), errors=(0.0, 0.0, 0.0), confidence=1.0, cycle_ms=1.0,
        solve_ms=1.0, solver_status="optimal", fallbacks=0, safety_state=safety_state,
    )  # fmt: skip


def test_the_robot_behind_a_stopped_one_may_not_close_on_it_but_may_back_away():
    """The column: robot 1 stopped 0.6 m ahead of robot 2, which drives at 0.4 m/s along +x."""
    guard = ProximityGuard(2, SETTINGS)
    guard.offer(state(1, 0.6, 0.0, "holding"), heard=10.0)
    assert SETTINGS.guard_m(0.4) == pytest.approx(0.65)
    reason = guard.blocks((0.0, 0.0, 0.0), (0.4, 0.0, 0.0), now=10.01)
    assert reason == "too close to robot 1, which stands (0.60 m, keeping 0.65 m)"
    assert guard.blocks((0.0, 0.0, 0.0), (-0.4, 0.0, 0.0), now=10.01) is None  # away
    assert guard.blocks((0.0, 0.0, 0.0), (0.0, 0.4, 0.0), now=10.01) is None  # along
    assert guard.blocks((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), now=10.01) is None  # turning in place
    # Facing the other way (θ = π), the same world motion is u = -0.4: still closing.
    assert guard.blocks((0.0, 0.0, math.pi), (-0.4, 0.0, 0.0), now=10.01) is not None


def test_a_running_robot_is_no_obstacle_until_it_goes_silent():
    guard = ProximityGuard(2, SETTINGS)
    guard.offer(state(1, 0.6, 0.0), heard=10.0)
    assert guard.blocks((0.0, 0.0, 0.0), (0.4, 0.0, 0.0), now=10.2) is None  # the formation keeps them apart
    assert guard.blocks((0.0, 0.0, 0.0), (0.4, 0.0, 0.0), now=10.26) is not None  # killed, or its cable cut
    guard.offer(state(1, 1.0, 0.0), heard=10.35)  # heard again, and ahead
    assert guard.blocks((0.0, 0.0, 0.0), (0.4, 0.0, 0.0), now=10.36) is None


def test_the_guard_grows_with_speed_and_ignores_the_robot_itself_and_slow_drift():
    guard = ProximityGuard(2, SETTINGS)
    guard.offer(state(2, 0.1, 0.0, "fault"), heard=10.0)  # its own state, echoed
    guard.offer(state(1, 0.52, 0.0, "fault"), heard=10.0)
    assert guard.blocks((0.0, 0.0, 0.0), (0.005, 0.0, 0.0), now=10.0) is None  # closing under 1 cm/s
    reason = guard.blocks((0.0, 0.0, 0.0), (0.1, 0.0, 0.0), now=10.0)  # guard 0.575 m
    assert reason is not None and reason.startswith("too close to robot 1")
    far = ProximityGuard(2, SETTINGS)
    far.offer(state(1, 0.7, 0.0, "fault"), heard=10.0)
    assert far.blocks((0.0, 0.0, 0.0), (0.4, 0.0, 0.0), now=10.0) is None  # 0.70 m > 0.65 m
    assert far.blocks((0.0, 0.0, 0.0), (1.2, 0.0, 0.0), now=10.0) is not None  # 0.85 m at 1.2 m/s
