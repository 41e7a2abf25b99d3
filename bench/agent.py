"""Cycle time and CPU of a real ``omni-agent --sim`` run, phase by phase, with a baseline.

    python bench/agent.py [--seconds 20] [--json]

Runs a leader (alone) for ``--seconds`` on simulated hardware and reports, from its run log,
the median and p95 of each phase of the cycle: odometry (drive feedback, odometry and the
particles' motion), localization (reading the estimate), NMPC (with the plan's publication), CAN
(wheel speed commands and SYNC), comms (telemetry), and the whole cycle (``leader cycle``, with
the agent's CPU: its threads' CPU time over the loop's wall time, in % of one core; and its p99
and maximum, which a long ``--seconds`` makes meaningful), plus the sampling period δ the agent
chose. The CPU is also given part by part (``cpu: ...`` rows: the agent's loop, its frames'
work, its other threads; the simulated camera, drives and body), and for the whole robot. Each
frame's work (line extraction and MCL update) runs on the camera's thread while the loop sleeps
(robot_agent/runtime/concurrent_localizer.py): ``frame work`` is its time per frame, not part of
any cycle, and its CPU is in the agent's. The simulated hardware (drives, their heartbeats, the
camera's rendering) runs on threads of the same process, and steps the simulated body on the
loop's thread for the run log's true pose; its CPU is on lines of its own and costs nothing on a
robot.

References, measured in the same run before the agent starts: the NMPC's solve and a frame's
work done back to back by ``bench/nmpc.py`` and ``bench/localization.py``; the agent's own
figures of the two give ``times_reference``, how many times the reference's median they take,
and ``baseline_times`` beside it is the baseline's fixed work after a sleep against the same
back to back: how much this phase of the machine makes work cost right after a sleep (about 1
in a fast phase), to read ``times_reference`` against.

Baseline, measured in the same run before the agent starts (:mod:`tools.machine_pace`): two
fixed pieces of work timed right after a sleep of one period, the way the loop wakes up every
cycle, and back to back; the gap between the two figures of each pair is the part of every
phase's figure that is the machine's, not the code's.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import _paths  # noqa: F401 (first: puts the repository on sys.path, keeps bench/can.py from shadowing python-can)

from bench.localization import drive_along, frame_work
from bench.nmpc import leader_case
from localization.camera import CameraModel
from localization.field import Field
from localization.lines import LineExtractor
from robot_agent.geometry import Path as TrackPath
from robot_agent.hardware import SIMULATED_CAMERA_THREAD
from robot_agent.runtime.cpu_usage import CpuUsage
from tools.machine_pace import AFTER_SLEEP, BACK_TO_BACK, baseline, print_rows, timing
from tools.scenario import load_scenario
from tools.sim import write_configs

NMPC_REFERENCE = "reference: NMPC solve, back to back (bench/nmpc.py: leader, N = 20)"
FRAME_REFERENCE = "reference: a frame's work, back to back (bench/localization.py: the agent's count)"


def references() -> list[dict]:
    """The agent's two largest pieces of work, done back to back in this run by their own
    benches: the leader's NMPC (N = 20, as the agent's; 5 s of closed loop) and a frame's line
    extraction and MCL update (the agent's particle count, 200 frames along the path)."""
    solves, _error = leader_case(20, 5.0, False)
    field = Field()
    poses, frames = drive_along(TrackPath.lemniscate(), field)
    frame = frame_work(field, LineExtractor(CameraModel()), poses, frames, "the agent's", 300)
    return [timing(NMPC_REFERENCE, solves), {**frame, "measure": FRAME_REFERENCE}]


def leader_arguments(folder: Path, seconds: float) -> list[str]:
    """``omni-agent``'s arguments for a leader alone on simulated hardware for ``seconds``, with
    omni-sim's leader file of the paper's scenario written into ``folder`` and its logs there."""
    leader = write_configs(folder, [0], load_scenario("paper").fleet_table)[0]
    return ["--role", "leader", "--robot", "0", "--config", str(leader), "--sim", "--duration", str(seconds),
            "--log-dir", str(folder), "--log-level", "WARNING"]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    results = baseline(0.02)
    reference = {row["measure"]: row for row in references()}
    results += reference.values()
    with tempfile.TemporaryDirectory() as folder:
        command = [sys.executable, "-m", "robot_agent.cli", *leader_arguments(Path(folder), args.seconds)]
        subprocess.run(command, check=True, timeout=args.seconds + 60)
        rows = [json.loads(line) for line in (Path(folder) / "robot0.jsonl").read_text().splitlines()]
        cpu = CpuUsage.read(Path(folder) / "robot0.cpu.json")
    rows = [row for row in rows if row["state"] == "running"]
    for phase in ["odometry", "localization", "nmpc", "can", "comms"]:
        results.append(timing(f"phase {phase}", [row["phases_ms"].get(phase, 0.0) / 1e3 for row in rows]))
    # The baseline's fixed work after a sleep of δ against back to back: the machine's share.
    pace = {row["measure"]: row["median_ms"] for row in results}
    machine = round(pace[AFTER_SLEEP] / pace[BACK_TO_BACK], 2)
    solves = [row["solve_ms"] / 1e3 for row in rows if row["solve_ms"] > 0]
    solve = timing("NMPC solve in the agent", solves)
    solve["times_reference"] = round(solve["median_ms"] / reference[NMPC_REFERENCE]["median_ms"], 2)
    solve["baseline_times"] = machine
    results.append(solve)
    frames = [row["phases_ms"]["frame"] / 1e3 for row in rows if "frame" in row["phases_ms"]]
    frame = timing("frame work (camera thread)", frames, frames=len(frames))
    frame["times_reference"] = round(frame["median_ms"] / reference[FRAME_REFERENCE]["median_ms"], 2)
    frame["baseline_times"] = machine
    results.append(frame)
    results.append(
        timing(
            "leader cycle",
            [row["cycle_ms"] / 1e3 for row in rows],
            tail=True,
            cpu_percent=round(cpu.percent(cpu.agent_s), 2),
            loop_cpu_percent=round(cpu.percent(cpu.loop_s), 2),
        )
    )
    results.append({"measure": "simulated hardware", "cpu_percent": round(cpu.percent(cpu.simulation_s), 2)})
    for part, seconds in cpu.parts(SIMULATED_CAMERA_THREAD).items():
        results.append({"measure": f"cpu: {part}", "cpu_percent": round(cpu.percent(seconds), 2)})
    whole = round(cpu.percent(cpu.process_s), 2)
    results.append({"measure": "cpu: robot (agent and simulated hardware)", "cpu_percent": whole})
    results.append(timing("sampling period δ", [row["dt"] for row in rows]))
    print_rows(results, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
