"""The order in which ``omni-fleet home`` sends robots back to their start poses (pure).

Each robot drives a straight line to its formation start pose at one speed (the agent's
``home_speed``, :mod:`robot_agent.control.manual`). Robots go in *waves*: the robots of one wave
move at once, the others stand (where they stand, or, once their wave is done, at their start
poses). A robot joins a wave only if, over the whole wave (sampled every ``step_s``), it keeps
``distance_m`` from every robot that stands and from every other robot of the wave; two robots
already closer than that may not get any closer. The longest lines go first, and each wave
takes every robot it can. When the longest line left is blocked before any robot of the wave
moves, that robot goes alone by a waypoint to one side of its line (0.8 to 3.2 m from it, beside
its middle, its quarters or its ends, on the field within ``bounds``); only when no waypoint
clears either is the plan refused with the robots left: the operator drives one of them out of
the way (``omni-fleet drive``). The field is convex and every start pose and waypoint lies on
it, so the straight lines between them stay on it.

Poses are (x, y [m], θ [rad]) in the field frame.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

Pose = tuple[float, float, float]


class NoSafeOrder(ValueError):
    """No robot of ``robots`` can move next without coming closer than the distance to another."""

    def __init__(self, robots: tuple[int, ...], distance_m: float) -> None:
        self.robots = robots
        names = ", ".join(str(robot) for robot in robots)
        super().__init__(
            f"no straight move keeps {distance_m:.2f} m between robots {names} and the others: "
            "drive one of them out of the way (omni-fleet drive ROBOT), then home again"
        )


@dataclass(frozen=True)
class HomePlan:
    """``waves``: robot ids, one tuple per wave, in order; ``at_home``: those already there;
    ``via``: the waypoint (x, y) of a robot that goes by one (it is alone in its wave)."""

    waves: tuple[tuple[int, ...], ...]
    at_home: tuple[int, ...]
    via: Mapping[int, tuple[float, float]] = field(default_factory=dict)

    def duration(self, poses: Mapping[int, Pose], goals: Mapping[int, Pose], speed: float) -> float:
        """The plan's driving time at ``speed`` [s] (each wave as long as its longest line)."""

        def length(robot: int) -> float:
            if robot in self.via:
                return _length(poses[robot], self.via[robot]) + _length(self.via[robot], goals[robot])
            return _length(poses[robot], goals[robot])

        return sum(max(length(r) for r in wave) / speed for wave in self.waves)


def _length(start: Sequence[float], goal: Sequence[float]) -> float:
    return math.hypot(goal[0] - start[0], goal[1] - start[1])


def _at(start: Sequence[float], goal: Sequence[float], speed: float, t: float) -> tuple[float, float]:
    """Where a robot driving from ``start`` to ``goal`` at ``speed`` is at ``t`` [s]."""
    length = _length(start, goal)
    if length == 0.0:
        return start[0], start[1]
    f = min(1.0, speed * t / length)
    return start[0] + f * (goal[0] - start[0]), start[1] + f * (goal[1] - start[1])


def plan_home(
    poses: Mapping[int, Pose],
    goals: Mapping[int, Pose],
    distance_m: float,
    speed: float,
    arrived_m: float = 0.03,
    step_s: float = 0.05,
    bounds: tuple[float, float] = (math.inf, math.inf),
) -> HomePlan:
    """The waves that bring every robot of ``goals`` from ``poses`` to its goal (see the module
    docstring; ``bounds``: the half length and half width of the field a waypoint may lie on
    [m]); NoSafeOrder when robots are left that none of the orders tried can move."""
    where = {robot: (poses[robot][0], poses[robot][1]) for robot in goals}
    at_home = tuple(sorted(r for r in goals if _length(poses[r], goals[r]) <= arrived_m))
    left = sorted((r for r in goals if r not in at_home), key=lambda r: -_length(poses[r], goals[r]))
    waves = []
    via: dict[int, tuple[float, float]] = {}
    while left:
        wave: list[int] = []
        for robot in left:
            if _keeps_distance([*wave, robot], where, goals, distance_m, speed, step_s):
                wave.append(robot)
            elif not wave:  # the longest line left is blocked: by a waypoint, alone, if one clears
                point = _waypoint(robot, where, goals, distance_m, speed, step_s, bounds)
                if point is not None:
                    wave, via[robot] = [robot], point
                    break
        if not wave:
            raise NoSafeOrder(tuple(sorted(left)), distance_m)
        waves.append(tuple(wave))
        for robot in wave:
            where[robot] = (goals[robot][0], goals[robot][1])
        left = [robot for robot in left if robot not in wave]
    return HomePlan(tuple(waves), at_home, via)


def _waypoint(robot, where, goals, distance_m, speed, step_s, bounds) -> tuple[float, float] | None:
    """A point beside ``robot``'s line home by which it can go alone, or None."""
    (x0, y0), (x1, y1) = where[robot], goals[robot][:2]
    length = math.hypot(x1 - x0, y1 - y0)
    nx, ny = (-(y1 - y0) / length, (x1 - x0) / length) if length > 0 else (1.0, 0.0)
    candidates = [
        (x0 + f * (x1 - x0) + offset * nx, y0 + f * (y1 - y0) + offset * ny)
        for offset in (0.8, -0.8, 1.6, -1.6, 2.4, -2.4, 3.2, -3.2)
        for f in (0.5, 0.75, 0.25, 1.0, 0.0)
    ]
    for point in candidates:
        if abs(point[0]) > bounds[0] or abs(point[1]) > bounds[1]:
            continue
        first = _keeps_distance([robot], where, {**goals, robot: (*point, 0.0)}, distance_m, speed, step_s)
        there = {**where, robot: point}
        if first and _keeps_distance([robot], there, goals, distance_m, speed, step_s):
            return point
    return None


def _keeps_distance(wave, where, goals, distance_m: float, speed: float, step_s: float) -> bool:
    """Whether the robots of ``wave`` can move at once, everyone else standing at ``where``."""
    starts = {r: (*where[r], 0.0) for r in where}
    ends = {r: goals[r] if r in wave else starts[r] for r in where}
    duration = max(_length(starts[r], ends[r]) for r in wave) / speed
    robots = sorted(where)
    first = {(a, b): math.dist(where[a], where[b]) for a in robots for b in robots if a < b}
    steps = max(1, math.ceil(duration / step_s))
    for k in range(steps + 1):
        t = duration * k / steps
        at = {r: _at(starts[r], ends[r], speed, t) for r in robots}
        for (a, b), initial in first.items():
            if a not in wave and b not in wave:
                continue
            if math.dist(at[a], at[b]) < min(distance_m, initial) - 1e-9:
                return False
    return True
