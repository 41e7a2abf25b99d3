"""The fleet's go/no-go before a start (``omni-fleet start``, and ``omni-sim``'s start): pure
logic on the robots' newest states, no I/O.

A fleet starts only when every robot of its formation (the leader and each follower slot) is
ready, and then all together. A robot is ready when its newest state is fresh, it runs its loop
held for the start (``stopped_by_command``; not faulted, not stopping, not already running), no
emergency stop is latched on it (an emergency stop is cleared on purpose, with ``omni-fleet
resume`` after its cause was seen to), its fleet clock is synchronized, its localization is
confident, and its estimate lies within a tolerance of its formation start pose (the pose the
formation gives it at s = 0, where the paper's experiment starts). Each robot that is not ready
gets one line saying why and what to do.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from comms.messages import RobotState
from robot_agent.geometry import LEADER, Formation, Path, start_pose
from robot_agent.geometry.angles import wrap_angle

Pose = tuple[float, float, float]  # x [m], y [m], θ [rad], field frame

HELD = "stopped_by_command"
EMERGENCY_STOP = "emergency stop"  # RobotState.held_for of a latched emergency stop


@dataclass(frozen=True)
class StartTolerance:
    """How close to ready a robot must be for the start.

    Attributes:
        position_m: the largest distance of its estimate from its start pose [m].
        heading_rad: the largest heading difference from its start pose [rad].
        min_confidence: the least localization confidence (0..1).
        max_age_s: the oldest its newest state may be [s] (robots publish at 10 Hz or more).
    """

    position_m: float = 0.10
    heading_rad: float = math.radians(10.0)
    min_confidence: float = 0.5
    max_age_s: float = 1.0


def start_poses(path: Path, formation: Formation) -> dict[int, Pose]:
    """Each robot's formation start pose (the leader: the path's start; follower i: its offsets
    (p_i, q_i) at s = 0, eqs. 4-5), by robot id."""
    return {robot: start_pose(path, formation, robot) for robot in (LEADER, *formation.followers)}


def not_ready(state: RobotState | None, age_s: float, start: Pose, tolerance: StartTolerance) -> str | None:
    """Why a robot whose newest state is ``state`` (``age_s`` old; None: never heard) may not
    start from ``start``; None when it may."""
    if state is None:
        return "not heard from: is its agent running, and on this fleet's network?"
    if age_s > tolerance.max_age_s:
        return f"silent for {age_s:.1f} s: is its agent still running?"
    if state.safety_state in ("fault", "stopping", "stopped"):
        return f"{state.safety_state}: its agent stopped; see its log (journalctl -u omni-agent) and restart it"
    if state.safety_state != HELD:
        return f"{state.safety_state}, not held for the start: stop the fleet first (omni-fleet stop)"
    if state.held_for == EMERGENCY_STOP:
        return "emergency stop latched: see to its cause, then clear it with omni-fleet resume"
    if not state.clock_synchronized:
        return "fleet clock not synchronized: is the leader up and reachable?"
    if state.confidence < tolerance.min_confidence:
        return (
            f"localization confidence {state.confidence:.2f} (at least {tolerance.min_confidence:g}): "
            "tell it where it stands (omni-fleet place)"
        )
    x, y, theta = state.pose
    distance = math.hypot(x - start[0], y - start[1])
    heading = abs(wrap_angle(theta - start[2]))
    if distance > tolerance.position_m or heading > tolerance.heading_rad:
        return (
            f"at ({x:.2f}, {y:.2f}) m, {math.degrees(theta):.0f}°: {distance:.2f} m and {math.degrees(heading):.0f}° "
            f"from its start pose ({start[0]:.2f}, {start[1]:.2f}) m, {math.degrees(start[2]):.0f}° (at most "
            f"{tolerance.position_m:g} m, {math.degrees(tolerance.heading_rad):.0f}°): put it there (omni-fleet home),"
            " or tell it where it stands (omni-fleet place)"
        )
    return None


def go_no_go(
    robots: Iterable[int],
    newest: Mapping[int, tuple[RobotState, float]],
    starts: Mapping[int, Pose],
    tolerance: StartTolerance,
) -> dict[int, str]:
    """The robots of ``robots`` that may not start, each with why (empty: go). ``newest``: each
    robot's newest state and its age [s]; ``starts``: each robot's start pose."""
    problems = {}
    for robot in sorted(robots):
        state, age = newest.get(robot, (None, math.inf))
        problem = not_ready(state, age, starts[robot], tolerance)
        if problem is not None:
            problems[robot] = problem
    return problems
