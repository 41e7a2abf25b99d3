"""Is the robot built the way eq. 7 says? Commanded motions against what the camera saw.

``omni-calibrate wheels --ground`` drives the robot, standing on the floor, forward (+x), to
its left (+y) and counter-clockwise on the spot (+ω), and measures each move twice: by the wheel
encoders read through eq. 7 (odometry: what the robot file believes happened) and by the
camera's localization (what happened). This module compares the two; it is pure math.

Each move is a displacement (Δx [m], Δy [m], Δθ [rad]) in the body frame at the move's start.
A robot whose drive frame is turned by ψ against the camera's (wheel 1 mounted at +30° instead
of -60°, say: see :mod:`drivers.kinematics`) shows every translation turned by ψ and the turn on
the spot unchanged; a mirrored one (two wheels' mounts exchanged) shows +y reversed, or the
turn reversed; wrong wheel radius or distance, a length off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.kinematics import world_to_body

DIRECTION_TOLERANCE_DEG = 15.0  # a translation seen this far off the odometry's direction is wrong
LENGTH_TOLERANCE = 0.25  # |seen / odometry - 1| above this: radius, distance or slip is wrong
SPURIOUS_TURN_RAD = 0.15  # a translation that also turned the robot this much is wrong
SPURIOUS_SHIFT_M = 0.05  # a turn on the spot that also moved the centre this far is wrong


@dataclass(frozen=True)
class Move:
    """One commanded motion and its two measurements (body frame at the move's start).

    Attributes:
        name: "+x", "+y" or "+ω": the commanded body velocity's only non-zero component.
        odometry: (Δx, Δy, Δθ) [m, m, rad] from the wheel encoders through eq. 7.
        seen: (Δx, Δy, Δθ) [m, m, rad] from the camera's localization.
    """

    name: str
    odometry: tuple[float, float, float]
    seen: tuple[float, float, float]


@dataclass(frozen=True)
class GeometryReport:
    """The verdict on a set of moves.

    Attributes:
        problems: one sentence per finding (empty: the robot moves as eq. 7 says).
        drive_frame_turn_deg: the mean angle from odometry's to the camera's direction over the
            translations [deg, (-180, 180]]: the turn of the drive frame against the camera's.
    """

    problems: tuple[str, ...]
    drive_frame_turn_deg: float


def body_displacement(start: tuple[float, float, float], end: tuple[float, float, float]) -> tuple[float, float, float]:
    """World poses (x, y, θ) [m, m, rad] → the motion from ``start`` to ``end`` in ``start``'s
    body frame (Δx, Δy along the body axes [m], Δθ wrapped to (-π, π] [rad])."""
    dx, dy = world_to_body(start[2], end[0] - start[0], end[1] - start[1])
    return (float(dx), float(dy), _wrap(end[2] - start[2]))


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def _degrees(angle: float) -> str:
    """``angle`` [rad] as whole signed degrees ("+90°"; never "-0°")."""
    return f"{round(math.degrees(angle)) + 0:+d}°"


def _direction(move: tuple[float, float, float]) -> str:
    return f"{math.hypot(move[0], move[1]):.2f} m towards {_degrees(math.atan2(move[1], move[0]))}"


def check_moves(moves: list[Move]) -> GeometryReport:
    """Compare each move's camera measurement with its odometry (see the module docstring)."""
    problems: list[str] = []
    turns: list[float] = []
    for move in moves:
        odometry, seen = move.odometry, move.seen
        wheels_said = f"the wheels drove {_direction(odometry)} and turned {_degrees(odometry[2])}"
        camera_saw = f"the camera saw {_direction(seen)} and {_degrees(seen[2])}"
        if move.name == "+ω":
            if odometry[2] == 0.0 or seen[2] / odometry[2] < 0.0:
                problems.append(f"commanded {move.name}: {wheels_said}, {camera_saw}: the robot turns the wrong way")
            elif abs(seen[2] / odometry[2] - 1.0) > LENGTH_TOLERANCE:
                ratio = seen[2] / odometry[2]
                problems.append(f"commanded {move.name}: {wheels_said}, {camera_saw}: {ratio:.2f} × the turn")
            if math.hypot(seen[0], seen[1]) > SPURIOUS_SHIFT_M:
                problems.append(f"commanded {move.name}: {wheels_said}, {camera_saw}: the centre moved")
            continue
        wheels_length, seen_length = math.hypot(odometry[0], odometry[1]), math.hypot(seen[0], seen[1])
        if wheels_length == 0.0 or seen_length == 0.0:
            problems.append(f"commanded {move.name}: {wheels_said}, {camera_saw}: no motion to compare")
            continue
        turn = _wrap(math.atan2(seen[1], seen[0]) - math.atan2(odometry[1], odometry[0]))
        turns.append(turn)
        if abs(math.degrees(turn)) > DIRECTION_TOLERANCE_DEG:
            problems.append(f"commanded {move.name}: {wheels_said}, {camera_saw}: {_degrees(turn)} off")
        elif abs(seen_length / wheels_length - 1.0) > LENGTH_TOLERANCE:
            ratio = seen_length / wheels_length
            problems.append(f"commanded {move.name}: {wheels_said}, {camera_saw}: {ratio:.2f} × the distance")
        if abs(seen[2]) > SPURIOUS_TURN_RAD:
            problems.append(f"commanded {move.name}: {wheels_said}, {camera_saw}: the robot turned as well")
    mean_turn = math.atan2(sum(math.sin(t) for t in turns), sum(math.cos(t) for t in turns)) if turns else 0.0
    return GeometryReport(tuple(problems), round(math.degrees(mean_turn), 1))
