"""omni-sim's figures of merit from the agents' run logs: the numbers of ``summary.json``.

Every figure is computed against the simulation's *true* poses (the run log's ``true`` column),
from the start command on (t = 0: the leader's first running cycle) and, for errors, after the
first ``SETTLE_S`` seconds. The keys are documented in the README.
"""

from __future__ import annotations

import json
import math
from pathlib import Path as FilePath

import numpy as np

from comms.messages import role_of
from robot_agent.geometry import LEADER, follower_reference
from robot_agent.geometry.angles import wrap_angles
from robot_agent.runtime.cpu_usage import CpuUsage
from tools.scenario import Scenario

SETTLE_S = 5.0  # errors are taken after this


Window = tuple[float, float]  # a span of fleet time [s), one run's of omni-sim --runs
WHOLE: Window = (-math.inf, math.inf)


def load(logs: FilePath, robot: int, window: Window = WHOLE) -> list[dict]:
    """Robot ``robot``'s run-log rows whose fleet time lies in ``window``."""
    file = logs / f"robot{robot}.jsonl"
    if not file.exists():
        return []
    rows = (json.loads(line) for line in file.read_text().splitlines() if line.strip())
    return [row for row in rows if window[0] <= row["t"] < window[1]]


def plan_counts(rows: list[dict], leader: list[dict]) -> tuple[int, int]:
    """(plans received, plans lost) of a follower, counted over the time it was listening.

    The leader logs how many plans it has published, a follower how many it has received; both
    stamp rows with fleet time (the follower's clock is synchronized to the leader's), so the
    leader's count over the follower's listening window is what the follower should have
    received (give or take one in flight).
    For the leader itself: (plans published, 0).
    """
    if rows is leader:
        return int(max((row.get("plans", 0) for row in leader), default=0)), 0
    heard = [row for row in rows if row.get("plans", 0) > 0]
    if not heard:
        return 0, int(max((row.get("plans", 0) for row in leader), default=0))
    first, last = heard[0], heard[-1]
    received = last["plans"] - first["plans"] + 1
    published = [row["plans"] for row in leader if "plans" in row and first["t"] <= row["t"] <= last["t"]]
    expected = published[-1] - published[0] + 1 if published else received
    return int(received), int(max(0, expected - received))


def rms(values) -> float:
    """Root mean square of the finite values; NaN when there are none."""
    values = np.asarray(values, float)
    values = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(values**2))) if values.size else math.nan


def largest(values) -> float:
    """The largest finite value; NaN when there is none."""
    values = np.asarray(values, float)
    values = values[np.isfinite(values)]
    return float(values.max()) if values.size else math.nan


def cpu_figures(logs: FilePath, robot: int) -> dict[str, float]:
    """The agent's CPU over its loop (``robot<N>.cpu.json``, robot_agent.runtime.cpu_usage), in % of one
    core: its own threads, and the simulated hardware's beside them; empty if the agent wrote none."""
    try:
        cpu = CpuUsage.read(logs / f"robot{robot}.cpu.json")
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    return {
        "agent_cpu_percent": round(cpu.percent(cpu.agent_s), 2),
        "simulation_cpu_percent": round(cpu.percent(cpu.simulation_s), 2),
    }


def start_time(leader: list[dict]) -> float:
    """t = 0 of a run: the leader's first running cycle (the start command), on the fleet clock."""
    return next((row["t"] for row in leader if row["state"] == "running"), leader[0]["t"])


def analyse(
    out: FilePath,
    codes: dict[int, int],
    scenario: Scenario,
    wall: float,
    window: Window = WHOLE,
) -> dict:
    """The summary of the run whose rows lie in ``window`` (fleet time [s]; omni-sim --runs
    gives each run its own)."""
    path, formation, speed_o = scenario.fleet.path, scenario.fleet.formation, scenario.fleet.speed
    duration = scenario.duration
    logs = out / "logs"
    data = {robot: load(logs, robot, window) for robot in codes}
    leader = data[LEADER]
    if not leader:
        return {
            "scenario": scenario.name,
            "duration_s": duration,
            "wall_s": wall,
            "error": "no leader log",
            "robots": [],
        }
    t0 = start_time(leader)
    data = {robot: [row for row in rows if row["t"] >= t0] for robot, rows in data.items()}  # from the start
    leader = data[LEADER]
    # The leader's true arc length over time (local projection, continuous over laps).
    arcs, s = [], 0.0
    for row in leader:
        s = path.project(row["true"][:2], s, 0.5).s
        arcs.append(s)
    leader_t = np.array([row["t"] for row in leader])
    s_true = np.array(arcs)
    summary_robots: list[dict[str, object]] = []
    formation_errors = []
    positions = {}
    for robot, rows in data.items():
        if not rows:
            summary_robots.append({"id": robot, "role": role_of(robot), "exit_code": codes[robot]})
            continue
        t = np.array([row["t"] for row in rows])
        true = np.array([row["true"] for row in rows])
        estimate = np.array([row["estimate"] for row in rows])
        positions[robot] = (t, true)
        settled = (t - t0) > SETTLE_S
        localization = np.hypot(*(true[:, :2] - estimate[:, :2]).T)
        heading_loc = np.abs(wrap_angles(true[:, 2] - estimate[:, 2]))
        if robot == LEADER:
            frame = path.frame(s_true)
            tracking = np.hypot(true[:, 0] - frame.x, true[:, 1] - frame.y)
            heading = np.abs(wrap_angles(true[:, 2] - frame.theta))
        else:
            s_c = np.interp(t, leader_t, s_true)
            reference = follower_reference(path, formation, robot, s_c, speed_o)
            formation_error = np.hypot(true[:, 0] - reference.x, true[:, 1] - reference.y)
            formation_errors.append(formation_error[settled])
            planned = np.array([row.get("reference", [np.nan] * 3) for row in rows])
            tracking = np.hypot(true[:, 0] - planned[:, 0], true[:, 1] - planned[:, 1])
            heading = np.abs(wrap_angles(true[:, 2] - planned[:, 2]))
        solve = np.array([row["solve_ms"] for row in rows if row["solve_ms"] > 0] or [np.nan])
        cycle = np.array([row["cycle_ms"] for row in rows])
        overruns = int(sum(1 for row in rows if row["cycle_ms"] > row["dt"] * 1e3))
        plans, lost = plan_counts(rows, leader)
        clock = np.array([abs(row.get("clock_error_ms", 0.0)) for row in rows])

        summary_robots.append(
            {
                "id": robot,
                "role": role_of(robot),
                "exit_code": codes[robot],
                "tracking_error_rms_m": rms(tracking[settled]),
                "tracking_error_max_m": largest(tracking[settled]),
                "heading_error_rms_rad": rms(heading[settled]),
                "localization_error_rms_m": rms(localization[settled]),
                "localization_heading_error_rms_rad": rms(heading_loc[settled]),
                "solve_ms_median": float(np.nanmedian(solve)),
                "solve_ms_p95": float(np.nanpercentile(solve, 95)),
                "cycle_ms_median": float(np.median(cycle)),
                "cycle_ms_p95": float(np.percentile(cycle, 95)),
                "cycles": len(rows),
                "overruns": overruns,
                **cpu_figures(logs, robot),
                "plans_received": plans,
                "plans_lost": lost,
                "clock_offset_error_ms": float(np.median(clock[settled])) if settled.any() else math.nan,
            }
        )
    errors = np.concatenate(formation_errors) if formation_errors else np.array([math.nan])
    # Closest approach of any two robots (true positions, on the leader's time grid).
    grid = leader_t[(leader_t - t0) > 1.0]
    closest = math.inf
    robots = sorted(positions)
    for i, a in enumerate(robots):
        for b in robots[i + 1 :]:
            ta, pa = positions[a]
            tb, pb = positions[b]
            common = grid[(grid >= max(ta[0], tb[0])) & (grid <= min(ta[-1], tb[-1]))]
            if common.size:
                dx = np.interp(common, ta, pa[:, 0]) - np.interp(common, tb, pb[:, 0])
                dy = np.interp(common, ta, pa[:, 1]) - np.interp(common, tb, pb[:, 1])
                closest = min(closest, float(np.min(np.hypot(dx, dy))))
    settled = (leader_t - t0) > SETTLE_S
    speed = (
        float((s_true[settled][-1] - s_true[settled][0]) / (leader_t[settled][-1] - leader_t[settled][0]))
        if settled.sum() > 2
        else math.nan
    )
    return {
        "scenario": scenario.name,
        "duration_s": duration,
        "wall_s": wall,
        "formation_error_rms_m": rms(errors),
        "formation_error_max_m": largest(errors),
        "min_robot_distance_m": closest,
        "leader_speed_mean_mps": speed,
        **fleet_load(summary_robots),
        "robots": summary_robots,
    }


def fleet_load(robots: list[dict]) -> dict[str, float]:
    """The whole fleet's real-time figures from the robots' summaries: the share of all their
    cycles that overran their sampling period [%], and the mean CPU of one robot (its agent and
    its simulated hardware) and of one agent alone [% of a core]; each NaN without figures."""
    cycles = sum(int(robot.get("cycles", 0)) for robot in robots)
    overruns = sum(int(robot.get("overruns", 0)) for robot in robots)
    measured = [robot for robot in robots if "agent_cpu_percent" in robot]
    agent = [float(robot["agent_cpu_percent"]) for robot in measured]
    total = [float(robot["agent_cpu_percent"]) + float(robot["simulation_cpu_percent"]) for robot in measured]
    return {
        "overruns_percent": 100.0 * overruns / cycles if cycles else math.nan,
        "robot_cpu_percent": float(np.mean(total)) if total else math.nan,
        "agent_cpu_percent": float(np.mean(agent)) if agent else math.nan,
    }
