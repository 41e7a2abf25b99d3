"""omni-agent processes for tests: loopback robot files, start, finish (process groups), run logs."""

from __future__ import annotations

import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import threading
import tomllib
from pathlib import Path as FilePath

from tomli_w import dumps
from zenoh_helpers import free_port

from robot_agent.geometry import LEADER
from tools.sim import robot_file_text, robot_table

EXAMPLES = FilePath(__file__).resolve().parent.parent / "examples"


def configs(folder: FilePath) -> tuple[FilePath, FilePath]:
    """A leader file listening on a free loopback port, and a follower file connecting to it
    (omni-sim's files: 1 s heartbeat timeout, since tests share the CPU with each other)."""
    port = free_port()
    shutil.copy(EXAMPLES / "fleet.toml", folder / "fleet.toml")
    (folder / "leader.toml").write_text(robot_file_text(LEADER, port))
    (folder / "follower.toml").write_text(robot_file_text(1, port))
    return folder / "leader.toml", folder / "follower.toml"


def bench_leader_text(
    can: str,
    heartbeat_timeout_ms: int,
    sdo_timeout_ms: int = 500,
    listen: tuple[str, ...] = (),
    slowness: float = 1.0,
) -> str:
    """A leader's robot file for a bench: alone (it waits for no follower), on the CAN interface
    ``can`` with these drive timeouts, Zenoh only on ``listen`` (omni-sim's robot file otherwise).
    On a computer ``slowness`` times slower than this one (the QEMU guest) the supervisor's time
    thresholds are that much longer: the camera's frame age, the overrun streak and the gap
    between cycles, which a loop 15-35 times slower exceeds all the time (it held from its first
    cycle to the test's end)."""
    return bench_robot_text(LEADER, can, heartbeat_timeout_ms, sdo_timeout_ms, listen, (), slowness)


def bench_robot_text(
    robot: int,
    can: str,
    heartbeat_timeout_ms: int,
    sdo_timeout_ms: int,
    listen: tuple[str, ...],
    connect: tuple[str, ...],
    slowness: float,
) -> str:
    """Robot ``robot``'s file for a bench (see :func:`bench_leader_text`; a leader waits for no
    follower), Zenoh listening on ``listen`` and connecting to ``connect``."""
    table = robot_table(robot, 7447)
    table["comms"] = {"mode": "peer", "listen": list(listen), "connect": list(connect), "multicast_scouting": False}
    table["drives"] = {
        "can": can,
        "node_ids": [1, 2, 3],
        "heartbeat_timeout_ms": heartbeat_timeout_ms,
        "sdo_timeout_ms": sdo_timeout_ms,
    }
    table["supervisor"] = {
        **({"wait_for_followers": False} if robot == LEADER else {}),
        "camera_timeout_s": min(5.0, round(0.3 * slowness, 2)),  # the robot file's bounds
        "max_overrun_streak": min(1000, round(10 * slowness)),
        "max_cycle_gap_s": min(5.0, round(0.15 * slowness, 2)),
    }
    return dumps(table)


def start(*args: str, file_size_limit: int | None = None, wrapper: tuple[str, ...] = ()) -> subprocess.Popen:
    """``omni-agent ARGS`` in a process group of its own; ``file_size_limit``: RLIMIT_FSIZE [bytes]
    (a full disk, as far as the run log can tell); ``wrapper``: a command it runs under (e.g.
    ``ip netns exec NAME``)."""

    def limit() -> None:
        if file_size_limit is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (file_size_limit, file_size_limit))

    return subprocess.Popen(
        [*wrapper, sys.executable, "-m", "robot_agent.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
        preexec_fn=limit,
    )


def sim_agent(
    role: str, robot: int, config: FilePath, *extra: str, file_size_limit: int | None = None
) -> subprocess.Popen:
    """``omni-agent --sim`` with a role, an id and a robot file, plus ``extra`` options."""
    return start(
        "--role", role, "--robot", str(robot), "--config", str(config), "--sim", *extra, file_size_limit=file_size_limit
    )


def finish(process: subprocess.Popen, timeout: float = 30.0) -> tuple[int, str]:
    """(exit code, the rest of the output) once ``process`` ends; after ``timeout`` [s] its process
    group is killed and :class:`subprocess.TimeoutExpired` raised.

    The rest is read through ``process.stdout``, the file object :func:`read_until` reads: what it
    buffered past its line is part of the rest (``Popen.communicate`` with a timeout reads the
    descriptor and loses it)."""
    chunks: list[str] = []

    def read_to_the_end() -> None:
        if process.stdout is not None:
            chunks.append(process.stdout.read())
        process.wait()

    reader = threading.Thread(target=read_to_the_end, daemon=True)
    reader.start()
    reader.join(timeout)
    try:
        if reader.is_alive():
            raise subprocess.TimeoutExpired(process.args, timeout)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(5)
        reader.join(10)  # the pipe closes with the group
    return process.returncode, "".join(chunks)


def kill_all(processes) -> None:
    """SIGKILL the process group of each process still running (a test's clean-up)."""
    for process in processes:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(10)


def rows(log_dir: FilePath, robot: int) -> list[dict]:
    return [json.loads(line) for line in (log_dir / f"robot{robot}.jsonl").read_text().splitlines()]


def listen_port(config: FilePath) -> int:
    """The loopback port a robot file listens on."""
    (endpoint,) = tomllib.loads(config.read_text())["comms"]["listen"]
    return int(endpoint.rsplit(":", 1)[1])


def operator_command(ports: tuple[int, ...], action: str, target: int = -1) -> None:
    """What ``omni-fleet`` does: a station (operator 200) on the fleet clock sends ``action``
    (three times, as the tool does); a resume acknowledges the robots' stops as their states
    showed them after 0.5 s of listening."""
    import time

    from comms import topics
    from comms.messages import RobotState
    from comms.publisher import Identity
    from comms.receiver import Receiver
    from comms.session import SessionSettings, open_session
    from robot_agent.config.robot import FleetNetwork
    from tools.fleet import acknowledgements, command_publisher, synchronized_clock

    session = open_session(SessionSettings(connect=tuple(f"tcp/127.0.0.1:{port}" for port in ports)))
    try:
        identity = Identity.new("lab", 200)
        states = Receiver(session, topics.robot_state("lab"), RobotState, "lab")
        clock = synchronized_clock(session, identity, FleetNetwork(), timeout=5.0)
        publisher = command_publisher(session, identity, action, clock.time)
        time.sleep(0.5)
        acknowledges = acknowledgements(states, target) if action == "resume" else ()
        for _ in range(3):
            publisher.put(action=action, target=target, acknowledges=acknowledges)
            time.sleep(0.05)
        publisher.close()
        states.close()
    finally:
        session.close()


def read_until(process: subprocess.Popen, text: str, seen: list[str]) -> str:
    """Read ``process``'s log until a line contains ``text`` (that line); fail at its end."""
    assert process.stdout is not None
    for line in process.stdout:
        seen.append(line)
        if text in line:
            return line
    raise AssertionError(f"never logged {text!r}:\n" + "".join(seen))
