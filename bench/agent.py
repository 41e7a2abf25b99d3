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
any cycle, and its CPU is in the agent's. The simulated
hardware (drives, their heartbeats, the camera's rendering: about 1.3 ms a frame) runs on threads
of the same process, and steps the simulated body on the loop's thread for the run log's true
pose; its CPU is on a line of its own and costs nothing on a robot.

Baseline, measured in the same run before the agent starts: two fixed pieces of work timed
right after a sleep of one period, the way the loop wakes up every cycle, and back to back: 200
small numpy operations (the same four 50 times, so warm after the first round) and one CAN frame
sent on a python-can virtual bus (code that runs once, as most of a cycle's code does). On this
machine a sleep costs the next cycle a cold start (the caches and branch predictors of a core
that idled, or that the host gave to another guest meanwhile): the gap between the two figures
of each pair is the part of every phase's figure that is the machine's, not the code's.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Callable
from pathlib import Path

import _paths  # noqa: F401 (first: puts the repository on sys.path, keeps bench/can.py from shadowing python-can)
import can
import numpy as np

from bench.figures import timing
from drivers.can_bus import open_bus
from robot_agent.hardware import SIMULATED_CAMERA_THREAD
from robot_agent.runtime.cpu_usage import CpuUsage
from tools.scenario import load_scenario
from tools.sim import write_configs


def _work(a: np.ndarray) -> float:
    total = 0.0
    for _ in range(50):
        total += float(np.sum(a * 2.0 + 1.0))
    return total


def _timed(name: str, work: Callable[[], object], sleep_s: float, repeats: int) -> dict:
    """``work()``'s time, each call right after a sleep of ``sleep_s`` [s] (0: back to back)."""
    times = []
    for _ in range(repeats):
        if sleep_s:
            time.sleep(sleep_s)
        start = time.perf_counter()
        work()
        times.append(time.perf_counter() - start)
    return timing(name, times)


def baseline(period_s: float, repeats: int = 200) -> list[dict]:
    """Two fixed pieces of work, each back to back and right after sleeping ``period_s`` [s]:
    200 small numpy operations (the same four, 50 times: warm after the first round), and one
    CAN frame sent on a python-can virtual bus (code run once, as most of a cycle's is)."""
    a = np.ones(64)
    rows = [
        _timed("baseline: fixed work, back to back", lambda: _work(a), 0.0, repeats),
        _timed("baseline: fixed work after a sleep of δ", lambda: _work(a), period_s, repeats),
    ]
    spec = f"virtual:bench-agent-{uuid.uuid4().hex}"
    sender, receiver = open_bus(spec), open_bus(spec)
    frame = can.Message(arbitration_id=0x201, data=bytes(6), is_extended_id=False)

    def send() -> None:
        sender.send(frame)

    try:
        rows.append(_timed("baseline: one CAN frame sent, back to back", send, 0.0, repeats))
        rows.append(_timed("baseline: one CAN frame sent after a sleep of δ", send, period_s, repeats))
    finally:
        sender.shutdown()
        receiver.shutdown()
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    results = baseline(0.02)
    with tempfile.TemporaryDirectory() as folder:
        leader = write_configs(Path(folder), [0], load_scenario("paper").fleet_table)[0]  # omni-sim's leader file
        command = [sys.executable, "-m", "robot_agent.cli", "--role", "leader", "--robot", "0", "--config", str(leader),
                   "--sim", "--duration", str(args.seconds), "--log-dir", folder, "--log-level", "WARNING"]  # fmt: skip
        subprocess.run(command, check=True, timeout=args.seconds + 60)
        rows = [json.loads(line) for line in (Path(folder) / "robot0.jsonl").read_text().splitlines()]
        cpu = CpuUsage.read(Path(folder) / "robot0.cpu.json")
    rows = [row for row in rows if row["state"] == "running"]
    for phase in ["odometry", "localization", "nmpc", "can", "comms"]:
        results.append(timing(f"phase {phase}", [row["phases_ms"].get(phase, 0.0) / 1e3 for row in rows]))
    frames = [row["phases_ms"]["frame"] / 1e3 for row in rows if "frame" in row["phases_ms"]]
    results.append(timing("frame work (camera thread)", frames, frames=len(frames)))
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
    for row in results:
        if args.json:
            print(json.dumps(row))
        else:
            figures = "   ".join(f"{key} {value}" for key, value in row.items() if key != "measure")
            print(f"{row['measure']:48s} {figures}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
