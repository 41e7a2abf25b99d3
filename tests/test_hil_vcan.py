"""Hardware in the loop across processes on SocketCAN vcan0.

As on a robot: the drives in a process of their own (``python -m drivers.sim --can
socketcan:vcan0``, strict simulated EPOS4), the agent in another (``omni-agent --hil``: the robot
file's CAN interface, a simulated body moved by the drives' encoders, the simulated camera). When
the agent dies at speed (SIGKILL), the drives see nothing but the host heartbeat stop, and must
stop the wheels by themselves within the heartbeat timeout plus the quick-stop ramp (a hung
agent, SIGSTOP, is checked at speed under systemd in ``tests/test_guest.py``).
The drives' process prints every node's state every 20 ms; the test reads it.

Needs vcan0 (``ip link add vcan0 type vcan``): in CI these run in the QEMU guest of
``tests/test_guest.py``. Bounds are times ``SLOWNESS`` (``tests/can_helpers.py``).
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from agent_helpers import EXAMPLES, bench_leader_text
from can_helpers import NO_VCAN, SLOWNESS, scaled

pytestmark = [pytest.mark.vcan, NO_VCAN, pytest.mark.timeout(600)]

# The robot file's heartbeat timeout, times the slowness of this computer (the guest's agent runs
# its loop about 15 times slower than on the host, so a robot's 250 ms would be lost to speed).
HEARTBEAT_TIMEOUT_MS = min(5000, round(500 * SLOWNESS))  # 5 s: the most a robot file may say
QUICK_STOP_RPM_S = 10_000  # the driver's quick-stop deceleration (0x6085), rpm/s
STATUS = re.compile(r"node (\d+): (\S+) (\S+) (-?\d+) rpm")


class DriveProcess:
    """``python -m drivers.sim`` on vcan0, its status lines read on a thread (stamped on arrival)."""

    def __init__(self) -> None:
        self.process = subprocess.Popen(
            [sys.executable, "-m", "drivers.sim", "--can", "socketcan:vcan0", "--status", "0.02"],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        self.lines: list[tuple[float, dict[int, tuple[str, str, int]]]] = []
        self.output: list[str] = []
        self.ready = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.output.append(line)
            if line.startswith("simulated EPOS4 nodes"):
                self.ready.set()
            nodes = {int(m[1]): (m[2], m[3], int(m[4])) for m in STATUS.finditer(line)}
            if nodes:
                self.lines.append((time.monotonic(), nodes))

    def wait(self, condition, timeout: float, alive=lambda: True) -> tuple[float, dict] | None:
        """The first status line from now on that satisfies ``condition``, (arrival time, nodes);
        None after ``timeout`` [s], or as soon as ``alive()`` is false."""
        start = len(self.lines)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and alive() and self.process.poll() is None:
            for stamp, nodes in self.lines[start:]:
                if condition(nodes):
                    return stamp, nodes
            time.sleep(0.01)
        return None

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(5)


def at_speed(nodes) -> bool:
    return any(abs(rpm) > 300 for _, _, rpm in nodes.values())


STEADY_REPORTS = 5  # the agent drove the wheels for this many status reports in a row


def wait_steady(drives: DriveProcess, timeout: float, alive) -> float | None:
    """When the wheels were at speed in :data:`STEADY_REPORTS` reports in a row (arrival time of
    the last), None after ``timeout`` [s] or once ``alive()`` is false. One report is not enough:
    in the guest the slow agent goes in and out of holding (commanding zero), and a blow struck
    just as it held would find the wheels stopping already, by the agent's own command."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and alive() and drives.process.poll() is None:
        recent = drives.lines[-STEADY_REPORTS:]
        if len(recent) == STEADY_REPORTS and all(at_speed(nodes) for _, nodes in recent):
            return recent[-1][0]
        time.sleep(0.005)
    return None


def standstill(nodes) -> bool:
    return all(abs(rpm) < 5 for _, _, rpm in nodes.values())


def leader_file(folder: Path) -> Path:
    (folder / "fleet.toml").write_text((EXAMPLES / "fleet.toml").read_text())
    (folder / "leader.toml").write_text(bench_leader_text("socketcan:vcan0", HEARTBEAT_TIMEOUT_MS, slowness=SLOWNESS))
    return folder / "leader.toml"


@pytest.fixture
def bench(tmp_path):
    drives = DriveProcess()
    agent = None
    try:
        assert drives.ready.wait(scaled(5.0)), "".join(drives.output)
        config = leader_file(tmp_path)
        with (tmp_path / "agent.log").open("w") as log:  # a file: a full pipe would stall the agent
            agent = subprocess.Popen(
                [sys.executable, "-m", "robot_agent.cli", "--role", "leader", "--robot", "0", "--config", str(config),
                 "--hil", "--start-running", "--log-dir", str(tmp_path)],  # a bench: no operator's start
                stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
            )  # fmt: skip
        yield drives, agent, tmp_path / "agent.log"
    finally:
        if agent is not None and agent.poll() is None:
            os.killpg(agent.pid, signal.SIGKILL)
            agent.wait(10)
        drives.close()


def stop_bound_s() -> float:
    """Heartbeat timeout, then the quick-stop ramp from the fastest motor speed seen (≤ 1500 rpm
    at the leader's 0.4 m/s), plus the status period and scheduling slack."""
    return HEARTBEAT_TIMEOUT_MS / 1000.0 + 1500 / QUICK_STOP_RPM_S + scaled(0.25)


def test_the_drives_stop_by_themselves_when_the_agent_dies_at_speed(bench):
    """SIGKILL at speed. A hung agent (SIGSTOP at speed) is the systemd guest's test
    (``tests/vm/systemd_checks.py``): the same drives' reaction, and the watchdog's."""
    drives, agent, log = bench
    signum = signal.SIGKILL
    # Start-up (imports, the NMPC's code, the first localization) takes about 30 s in the guest.
    moving = wait_steady(drives, min(scaled(30.0), 180.0), alive=lambda: agent.poll() is None)
    assert moving is not None, "the agent never drove the wheels:\n" + log.read_text()[-3000:]
    os.killpg(agent.pid, signum)
    struck = time.monotonic()
    after = drives.wait(lambda nodes: True, scaled(0.2))  # the first report after the blow
    assert after is not None and not standstill(after[1]), "the wheels were still already: nothing shown"
    stopped = drives.wait(standstill, 3 * stop_bound_s())
    assert stopped is not None, "the wheels kept turning after the agent got " + signum.name
    assert stopped[0] - struck <= stop_bound_s(), (stopped[0] - struck, stop_bound_s())
    # What the drives did, as maxon's 0x1029 = 0 and 0x6007 = 3 (quick stop) say:
    final = drives.wait(lambda nodes: all(nmt == "pre-operational" for nmt, _, _ in nodes.values()), scaled(2.0))
    assert final is not None, drives.output[-1]
    assert all(state == "QUICK_STOP_ACTIVE" for _, state, _ in final[1].values()), final
