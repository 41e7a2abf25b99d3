"""The agent's start-up: from the command to its control loop running, against Python's own.

    python bench/startup.py [--runs 7] [--json]

Each run starts ``omni-agent --role leader --sim`` on omni-sim's leader file (the paper's fleet)
and times the command until the agent logs ``-> running`` (imports, the robot file with its
checks, condition (12), the simulated drives and camera, the Zenoh session, the drives enabled).
Baselines in the same run: ``python -c pass``, and the interpreter importing the libraries the
agent needs (numpy, casadi, scipy.linalg, cv2, canopen, zenoh), which no change of ours can cut.
The first run fills the caches (the compiled NMPC code, the parsed dictionaries) and is left
out, as a robot's first boot is.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _paths  # noqa: F401 (first: puts the repository on sys.path)

from tools.machine_pace import timing
from tools.scenario import load_scenario
from tools.sim import write_configs

LIBRARIES = "import numpy, casadi, scipy.linalg, cv2, canopen, zenoh"


def until_running(command: list[str]) -> float:
    """Seconds from starting ``command`` to its "-> running" line; then it is stopped."""
    start = time.perf_counter()
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert process.stdout is not None
        for line in process.stdout:
            if "-> running" in line:
                return time.perf_counter() - start
        raise RuntimeError(f"the agent ended without running (exit {process.wait()})")
    finally:
        process.terminate()
        process.wait(timeout=30)


def until_exit(command: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(command, check=True, timeout=60)
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=7)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as folder:
        leader = write_configs(Path(folder), [0], load_scenario("paper").fleet_table)[0]  # omni-sim's leader file
        agent = [sys.executable, "-m", "robot_agent.cli", "--role", "leader", "--robot", "0", "--config", str(leader),
                 "--sim", "--duration", "30", "--log-level", "INFO"]  # fmt: skip
        until_running(agent)  # fills the caches
        runs = {
            "baseline: python -c pass": [until_exit([sys.executable, "-c", "pass"]) for _ in range(args.runs)],
            "baseline: python importing the libraries": [
                until_exit([sys.executable, "-c", LIBRARIES]) for _ in range(args.runs)
            ],
            "agent start to running (leader, --sim)": [until_running(agent) for _ in range(args.runs)],
        }
    for name, seconds in runs.items():
        row = timing(name, seconds, runs=args.runs)
        if args.json:
            print(json.dumps(row))
        else:
            print(f"{row['measure']:42s} median_ms {row['median_ms']:8.1f}   p95_ms {row['p95_ms']:8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
