"""Lockstep closed loops shared by the controller tests: pure math, no processes, no clocks."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from drivers.kinematics import integrate_body_velocity, paper_layout
from robot_agent.control import FollowerMPC, LeaderMPC, MPCSettings
from robot_agent.control.limits import ControlConstraints
from robot_agent.geometry import Formation, Path, follower_reference

KINEMATICS = paper_layout(30.0, 0.185, 0.04)
U_O = 0.4


@dataclass
class Trace:
    """What a closed loop did, one entry per step."""

    t: list[float] = field(default_factory=list)
    error: list[float] = field(default_factory=list)  # lateral (leader) or position (follower) error [m]
    progress_rate: list[float] = field(default_factory=list)  # d s / dt of the robot's projection [m/s]
    commands: list[np.ndarray] = field(default_factory=list)
    dts: list[float] = field(default_factory=list)
    statuses: list[str] = field(default_factory=list)

    def after(self, time: float, values: list[float]) -> np.ndarray:
        t = np.asarray(self.t)
        return np.asarray(values)[t > time]


def check_constraints(constraints: ControlConstraints, trace: Trace) -> float:
    """Largest violation of wheel speed, wheel acceleration, body speed and yaw rate limits."""
    limits = constraints.limits
    worst = 0.0
    previous = np.zeros(3)
    for command, dt in zip(trace.commands, trace.dts, strict=True):
        wheels = KINEMATICS.wheel_speeds(*command[:3])  # eq. 7
        worst = max(worst, float(np.max(np.abs(wheels))) - limits.max_wheel_speed)
        change = wheels - KINEMATICS.wheel_speeds(*previous)
        worst = max(worst, float(np.max(np.abs(change))) - limits.max_wheel_acceleration * dt)
        worst = max(worst, math.hypot(command[0], command[1]) - limits.max_speed)
        worst = max(worst, abs(command[2]) - limits.max_yaw_rate)
        if len(command) == 4:
            worst = max(worst, -command[3], command[3] - limits.max_path_rate)
        previous = command[:3]
    return worst


def run_leader(mpc: LeaderMPC, start_offset: tuple[float, float, float], duration: float, dts) -> Trace:
    """The leader from ``start_offset`` (along, left, heading) relative to the path at s = 0."""
    path = mpc.path
    frame = path.frame(0.0)
    tangent, normal = path.tangent(0.0), path.normal(0.0)
    along, left, heading = start_offset
    pose = (
        float(frame.x + along * tangent[0] + left * normal[0]),
        float(frame.y + along * tangent[1] + left * normal[1]),
        float(frame.theta) + heading,
    )
    mpc.reset(pose, s_guess=0.0)
    trace = Trace()
    t, s_robot = 0.0, path.project(pose[:2], 0.0, 0.5).s
    step = 0
    while t < duration:
        dt = dts(step)
        solution = mpc.solve(pose, dt)
        trace.commands.append(solution.controls[0].copy())
        trace.dts.append(dt)
        trace.statuses.append(solution.stats.status)
        pose = integrate_body_velocity(pose, *solution.command, dt)
        t += dt
        projection = path.project(pose[:2], s_robot, 0.5)
        trace.t.append(t)
        trace.error.append(abs(projection.lateral))
        trace.progress_rate.append((projection.s - s_robot) / dt)
        s_robot = projection.s
        step += 1
    return trace


def run_follower(
    mpc: FollowerMPC,
    path: Path,
    formation: Formation,
    follower: int,
    duration: float,
    dts,
    start_error=(0.2, -0.1, 0.3),
) -> Trace:
    """A follower behind a simulated leader whose C moves at u_o along the path."""
    n = mpc.settings.horizon
    reference = follower_reference(path, formation, follower, 0.0, U_O)
    pose = (reference.x + start_error[0], reference.y + start_error[1], reference.theta + start_error[2])
    trace = Trace()
    t, step = 0.0, 0
    while t < duration:
        dt = dts(step)
        horizon = follower_reference(path, formation, follower, U_O * (t + dt * np.arange(n + 1)), U_O)
        solution = mpc.solve(pose, horizon, dt)
        trace.commands.append(solution.command.copy())
        trace.dts.append(dt)
        trace.statuses.append(solution.stats.status)
        pose = integrate_body_velocity(pose, *solution.command, dt)
        t += dt
        now = follower_reference(path, formation, follower, U_O * t, U_O)
        trace.t.append(t)
        trace.error.append(math.hypot(pose[0] - now.x, pose[1] - now.y))
        step += 1
    return trace


def settings(**overrides) -> MPCSettings:
    return MPCSettings(wheel_matrix=KINEMATICS.wheel_rows, **overrides)
