"""Formation offsets in curvilinear coordinates with quintic transitions (paper, eqs. 1-3).

Each follower i has an offset (p_i, q_i) relative to the leader's reference point C: p along the
path (negative = behind), q along the left normal (positive = left), both in metres and both
functions of C's *cumulative* arc length s_c [m] (it keeps growing over several laps).

A formation is a list of named *shapes* (an offset per follower) and a *schedule*: the first
shape holds from s_c = 0; each later entry changes to another shape over a window [s_start,
s_end] of s_c. Inside the window every coordinate moves by eq. 3,

    q(s) = q_start + (q_end - q_start) (6 s_d⁵ - 15 s_d⁴ + 10 s_d³),  s_d = (s - s_start)/(s_end - s_start),

the quintic whose value, first and second derivatives match the constant offsets at both ends
(eq. 2). A coordinate may have its own sub-window inside the entry's window, so that one follower
can drop back before the others close in (the paper's triangle → column switch). The last shape
holds forever.

:meth:`Formation.check` validates a formation on an actual path: the follower's path point must
keep moving forward (1 + dp/ds_c > 0), the offset curve must stay clear of the path's centres of
curvature (|q k| < 1 - margin, else H of eq. 5 → 0 and the offset curve gets a cusp), and no two
reference points (leader included) may come closer than 2 × robot radius + margin.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from robot_agent.geometry.path import Path

"""Formations shipped with the package, by name."""


class FormationError(ValueError):
    """A formation that is inconsistent or unsafe on its path."""


@dataclass(frozen=True)
class Ramp:
    """One coordinate moving from ``start_value`` to ``end_value`` over s_c ∈ [s_start, s_end] (eq. 3)."""

    s_start: float
    s_end: float
    start_value: float
    end_value: float


@dataclass(frozen=True)
class OffsetProfile:
    """A coordinate (p or q) of one follower as a function of s_c: constants joined by quintics."""

    initial: float
    ramps: tuple[Ramp, ...] = ()

    @functools.cached_property
    def ramp_table(self) -> NDArray:
        """The ramps as rows (s_start, s_end, start value, end value) [m]: for the compiled
        reference (robot_agent/geometry/_kernels.c), which evaluates what :meth:`evaluate` does."""
        rows = [(ramp.s_start, ramp.s_end, ramp.start_value, ramp.end_value) for ramp in self.ramps]
        return np.ascontiguousarray(np.array(rows, dtype=float).reshape(-1, 4))

    def evaluate(self, s_c: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """(value [m], d/ds_c [-], d²/ds_c² [1/m]) at s_c (any shape)."""
        s = np.asarray(s_c, dtype=float)
        value = np.full(s.shape, self.initial)
        first = np.zeros(s.shape)
        second = np.zeros(s.shape)
        # A ramp wholly ahead of every s changes nothing, one wholly behind them sets the value
        # only: the same numbers without the quintic's dozen array operations (a control
        # horizon meets a ramp in few cycles; NaNs compare false and take the full path).
        low, high = (float(s.min()), float(s.max())) if s.size else (0.0, 0.0)
        for ramp in self.ramps:
            if high <= ramp.s_start:
                continue
            if low >= ramp.s_end:
                value = np.full(s.shape, ramp.end_value)
                continue
            width = ramp.s_end - ramp.s_start
            change = ramp.end_value - ramp.start_value
            sd = np.clip((s - ramp.s_start) / width, 0.0, 1.0)
            inside = (s > ramp.s_start) & (s < ramp.s_end)
            after = s >= ramp.s_end
            blend = sd**3 * (10.0 + sd * (-15.0 + 6.0 * sd))  # eq. 3
            blend_1 = 30.0 * sd**2 * (1.0 - sd) ** 2  # d blend / d s_d
            blend_2 = 60.0 * sd * (1.0 - sd) * (1.0 - 2.0 * sd)  # d² blend / d s_d²
            value = np.where(inside, ramp.start_value + change * blend, value)
            value = np.where(after, ramp.end_value, value)
            first = np.where(inside, change * blend_1 / width, first)
            second = np.where(inside, change * blend_2 / width**2, second)
        return value, first, second


@dataclass(frozen=True)
class FormationOffset:
    """Offset of one follower at s_c: p, q [m] and their derivatives with respect to s_c."""

    p: NDArray
    dp: NDArray
    ddp: NDArray
    q: NDArray
    dq: NDArray
    ddq: NDArray


@dataclass(frozen=True)
class Shape:
    """A named formation shape: follower id → (p, q) [m]."""

    name: str
    offsets: dict[int, tuple[float, float]]


@dataclass(frozen=True)
class ScheduleEntry:
    """Change to ``shape`` over s_c ∈ ``window``; ``windows`` overrides it per (follower, 'p'|'q').

    The first entry of a schedule has no window: it is the shape from s_c = 0.
    """

    shape: str
    window: tuple[float, float] | None = None
    windows: dict[tuple[int, str], tuple[float, float]] = field(default_factory=dict)


@dataclass(frozen=True)
class SafetyLimits:
    """What :meth:`Formation.check` demands.

    Attributes:
        robot_radius: radius of the circle that holds a robot [m].
        clearance: extra distance kept between two robots' circles [m].
        curvature_margin: |q k| must stay below 1 - curvature_margin.
        min_progress: 1 + dp/ds_c must stay above this (the follower's path point moves on).
        step: spacing of the s_c samples of the check [m].
    """

    robot_radius: float = 0.25
    clearance: float = 0.1
    curvature_margin: float = 0.2
    min_progress: float = 0.05
    step: float = 0.01


class Formation:
    """Offsets (p_i(s_c), q_i(s_c)) of every follower, from shapes and a schedule."""

    def __init__(
        self,
        name: str,
        shapes: dict[str, Shape],
        schedule: list[ScheduleEntry],
        version: int = 1,
    ) -> None:
        self.name = name
        self.version = version
        self.shapes = dict(shapes)
        self.schedule = list(schedule)
        self._profiles = self._build_profiles()

    def _build_profiles(self) -> dict[int, dict[str, OffsetProfile]]:
        if not self.schedule:
            raise FormationError("the schedule is empty")
        names = set(self.shapes)
        for index, entry in enumerate(self.schedule):
            if entry.shape not in names:
                raise FormationError(f"schedule[{index}]: unknown shape {entry.shape!r}")
        if self.schedule[0].window is not None:
            raise FormationError("schedule[0]: the first entry is the starting shape, without a window")
        followers = sorted(self.shapes[self.schedule[0].shape].offsets)
        if not followers:
            raise FormationError("the formation has no followers")
        for shape in self.shapes.values():
            if sorted(shape.offsets) != followers:
                raise FormationError(
                    f"shape {shape.name!r} has followers {sorted(shape.offsets)}, expected {followers}"
                )
        profiles: dict[int, dict[str, OffsetProfile]] = {}
        first = self.shapes[self.schedule[0].shape]
        previous_end = 0.0
        ramps: dict[tuple[int, str], list[Ramp]] = {(f, c): [] for f in followers for c in "pq"}
        current = {(f, c): first.offsets[f]["pq".index(c)] for f in followers for c in "pq"}
        for index, entry in enumerate(self.schedule[1:], start=1):
            if entry.window is None:
                raise FormationError(f"schedule[{index}]: a change of shape needs a window")
            start, end = entry.window
            if not end > start:
                raise FormationError(f"schedule[{index}]: window must increase, got [{start}, {end}]")
            if start < previous_end:
                raise FormationError(
                    f"schedule[{index}]: window starts at {start} m, inside the previous "
                    f"transition (ends at {previous_end} m)"
                )
            previous_end = end
            for (follower, coordinate), (sub_start, sub_end) in entry.windows.items():
                if (follower, coordinate) not in current:
                    raise FormationError(
                        f"schedule[{index}]: window for unknown follower/coordinate {follower}.{coordinate}"
                    )
                if not (start <= sub_start < sub_end <= end):
                    raise FormationError(
                        f"schedule[{index}]: window of {follower}.{coordinate} "
                        f"[{sub_start}, {sub_end}] must increase and lie inside [{start}, {end}]"
                    )
            target = self.shapes[entry.shape]
            for key in current:
                follower, coordinate = key
                value = target.offsets[follower]["pq".index(coordinate)]
                if value != current[key]:
                    sub_start, sub_end = entry.windows.get(key, (start, end))
                    ramps[key].append(Ramp(sub_start, sub_end, current[key], value))
                    current[key] = value
        for follower in followers:
            profiles[follower] = {
                c: OffsetProfile(first.offsets[follower]["pq".index(c)], tuple(ramps[(follower, c)])) for c in "pq"
            }
        return profiles

    # -- evaluation ---------------------------------------------------------------------------
    @property
    def followers(self) -> list[int]:
        """Follower ids, in increasing order (the paper's F1, F2 are 1, 2)."""
        return sorted(self._profiles)

    @property
    def schedule_end(self) -> float:
        """s_c [m] after which the offsets no longer change."""
        ends = [entry.window[1] for entry in self.schedule if entry.window is not None]
        return max(ends, default=0.0)

    def profiles(self, follower: int) -> tuple[OffsetProfile, OffsetProfile]:
        """(p, q) of ``follower`` as functions of s_c."""
        try:
            profile = self._profiles[follower]
        except KeyError:
            raise FormationError(
                f"formation {self.name!r} has no follower {follower} (followers: {self.followers})"
            ) from None
        return profile["p"], profile["q"]

    def offset(self, follower: int, s_c: ArrayLike) -> FormationOffset:
        """Offset of ``follower`` at leader arc length(s) ``s_c`` [m]."""
        p_profile, q_profile = self.profiles(follower)
        p, dp, ddp = p_profile.evaluate(s_c)
        q, dq, ddq = q_profile.evaluate(s_c)
        return FormationOffset(p, dp, ddp, q, dq, ddq)

    def check(self, path: Path, limits: SafetyLimits | None = None) -> None:
        """Raise :class:`FormationError` if the formation is unsafe or ill-posed on ``path``.

        s_c is sampled from 0 to the end of the schedule plus one lap on a closed path, and over
        the path's length on an open one; errors name the robots and the s_c where it happens.
        """
        limits = limits or SafetyLimits()
        end = self.schedule_end + path.length if path.closed else path.length
        s_c = np.arange(0.0, end + limits.step, limits.step)
        positions = {0: path.point(s_c)}  # the leader's reference point C
        for follower in self.followers:
            offset = self.offset(follower, s_c)
            progress = 1.0 + offset.dp
            bad = np.flatnonzero(progress <= limits.min_progress)
            if bad.size:
                raise FormationError(
                    f"follower {follower}: p changes too fast at s_c = {s_c[bad[0]]:.2f} m "
                    f"(1 + dp/ds = {progress[bad[0]]:.3f} <= {limits.min_progress}): "
                    "its path point would stop or run backwards; widen the transition"
                )
            s_i = s_c + offset.p
            bend = np.abs(offset.q * path.curvature(s_i))
            bad = np.flatnonzero(bend >= 1.0 - limits.curvature_margin)
            if bad.size:
                i = bad[0]
                raise FormationError(
                    f"follower {follower}: offset q = {float(offset.q[i]):+.2f} m is too close to "
                    f"the path's radius of curvature {1.0 / abs(float(path.curvature(s_i[i]))):.2f} m "
                    f"at s_c = {s_c[i]:.2f} m (|q k| = {bend[i]:.2f}, limit "
                    f"{1.0 - limits.curvature_margin:.2f})"
                )
            positions[follower] = path.point(s_i) + offset.q[:, None] * path.normal(s_i)
        minimum = 2.0 * limits.robot_radius + limits.clearance
        robots = sorted(positions)
        for a_index, a in enumerate(robots):
            for b in robots[a_index + 1 :]:
                distance = np.linalg.norm(positions[a] - positions[b], axis=1)
                bad = np.flatnonzero(distance < minimum)
                if bad.size:
                    i = bad[np.argmin(distance[bad])]
                    raise FormationError(
                        f"{_robot_name(a)} and {_robot_name(b)} come {distance[i]:.2f} m apart at "
                        f"s_c = {s_c[i]:.2f} m (minimum {minimum:.2f} m = 2 × robot radius "
                        f"{limits.robot_radius} m + clearance {limits.clearance} m)"
                    )


def _robot_name(robot: int) -> str:
    return "the leader" if robot == 0 else f"follower {robot}"
