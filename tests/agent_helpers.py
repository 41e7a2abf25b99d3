"""omni-agent processes for tests: loopback robot files, start, finish (process groups), run logs."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path as FilePath

from zenoh_helpers import free_port

from robot_agent.geometry import LEADER
from tools.sim import robot_file_text

EXAMPLES = FilePath(__file__).resolve().parent.parent / "examples"


def configs(folder: FilePath) -> tuple[FilePath, FilePath]:
    """A leader file listening on a free loopback port, and a follower file connecting to it
    (omni-sim's files: 1 s heartbeat timeout, since tests share the CPU with each other)."""
    port = free_port()
    shutil.copy(EXAMPLES / "fleet.toml", folder / "fleet.toml")
    (folder / "leader.toml").write_text(robot_file_text(LEADER, port))
    (folder / "follower.toml").write_text(robot_file_text(1, port))
    return folder / "leader.toml", folder / "follower.toml"


def start(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "robot_agent.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


def sim_agent(role: str, robot: int, config: FilePath, *extra: str) -> subprocess.Popen:
    """``omni-agent --sim`` with a role, an id and a robot file, plus ``extra`` options."""
    return start("--role", role, "--id", str(robot), "--config", str(config), "--sim", *extra)


def finish(process: subprocess.Popen, timeout: float = 30.0) -> tuple[int, str]:
    try:
        output, _ = process.communicate(timeout=timeout)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(5)
    return process.returncode, output


def rows(log_dir: FilePath, robot: int) -> list[dict]:
    return [json.loads(line) for line in (log_dir / f"robot{robot}.jsonl").read_text().splitlines()]
