"""Cycle time of a real ``omni-agent --sim`` run, phase by phase.

    python bench/agent.py [--seconds 10] [--json]

Runs a leader (alone) for ``--seconds`` on simulated hardware and reports, from its run log,
the median and p95 of each phase of the cycle: odometry (drive feedback and odometry),
localization (the newest frame's line extraction and MCL update, when a frame arrived), NMPC,
CAN (wheel speed commands and SYNC), comms (telemetry), and the whole cycle, plus the sampling
period δ the agent chose. The simulated camera renders on its own thread; its cost (about
1.6 ms a frame, see bench/localization.py) is not in the cycle and costs nothing on a robot.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import _paths  # noqa: F401 (first: puts the repository on sys.path, keeps bench/can.py from shadowing python-can)
import numpy as np

from tools.scenario import load_scenario
from tools.sim import write_configs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as folder:
        leader = write_configs(Path(folder), [0], load_scenario("paper").fleet_table)[0]  # omni-sim's leader file
        command = [sys.executable, "-m", "robot_agent.cli", "--role", "leader", "--id", "0", "--config", str(leader),
                   "--sim", "--duration", str(args.seconds), "--log-dir", folder, "--log-level", "WARNING"]  # fmt: skip
        subprocess.run(command, check=True, timeout=args.seconds + 60)
        rows = [json.loads(line) for line in (Path(folder) / "robot0.jsonl").read_text().splitlines()]
    rows = [row for row in rows if row["state"] == "running"]
    phases = ["odometry", "localization", "nmpc", "can", "comms"]
    results = []
    for phase in phases:
        values = np.array([row["phases_ms"].get(phase, 0.0) for row in rows])
        results.append(
            {
                "phase": phase,
                "median_ms": round(float(np.median(values)), 4),
                "p95_ms": round(float(np.percentile(values, 95)), 4),
            }
        )
    cycle = np.array([row["cycle_ms"] for row in rows])
    results.append(
        {
            "phase": "total cycle",
            "median_ms": round(float(np.median(cycle)), 4),
            "p95_ms": round(float(np.percentile(cycle, 95)), 4),
        }
    )
    period = np.array([row["dt"] for row in rows]) * 1e3
    results.append(
        {
            "phase": "sampling period δ",
            "median_ms": round(float(np.median(period)), 4),
            "p95_ms": round(float(np.percentile(period, 95)), 4),
        }
    )
    for row in results:
        if args.json:
            print(json.dumps(row))
        else:
            print(f"{row['phase']:20s} median {row['median_ms']:8.3f} ms   p95 {row['p95_ms']:8.3f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
