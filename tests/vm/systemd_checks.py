"""What ``tests/test_guest.py`` checks of the agent's systemd unit, run inside the guest's systemd.

The guest boots Debian's systemd with the project's ``deploy/systemd/omni-agent.service``
(``tests/vm/systemd_guest.py`` installs it) and the simulated drives in a unit of their own on
``can0`` (a vcan interface). This script runs as a oneshot unit after boot, drives ``systemctl``
as an operator would and writes what it saw to ``/scratch/systemd-checks.json``; the host test
makes the asserts. Then it powers the guest off. Steps:

1. start: READY (``systemctl start`` of a Type=notify unit returns after it), the status text,
   the watchdog pinged (its timestamp moves) for 10 s without a restart;
2. SIGKILL of the agent: the drives stop by themselves; systemd restarts the agent;
3. SIGSTOP of the agent: the watchdog fires, systemd kills and restarts it; the drives stop;
4. stop: within TimeoutStopSec, exit status 0, the drives disabled;
5. a broken robot file: ``--check`` in ExecStartPre exits 2 and the unit is not restarted.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
import traceback
from pathlib import Path

UNIT = "omni-agent.service"
DRIVES_LOG = Path("/run/omni-drives.log")
RESULTS = Path("/scratch/systemd-checks.json")
ROBOT_FILE = Path("/etc/omniformation/robot.toml")
STATUS = re.compile(r"node (\d+): (\S+) (\S+) (-?\d+) rpm")


def show(*properties: str) -> dict[str, str]:
    output = subprocess.run(
        ["systemctl", "show", UNIT, *(f"--property={name}" for name in properties)],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    return dict(line.split("=", 1) for line in output.splitlines() if "=" in line)


def systemctl(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run(["systemctl", *args], capture_output=True, text=True, timeout=timeout)


class DriveWatch:
    """The drives' status lines (``python -m drivers.sim --status``, written to a file by their
    unit), read as the file grows and stamped with their arrival (monotonic) time."""

    def __init__(self, path: Path) -> None:
        self.path, self.offset = path, 0
        self.lines: list[tuple[float, list[tuple[str, str, int]]]] = []  # (arrival, [(nmt, state, rpm)])

    def read(self) -> None:
        if not self.path.exists():
            return
        with self.path.open() as file:
            file.seek(self.offset)
            for line in file:
                nodes = [(m[2], m[3], int(m[4])) for m in STATUS.finditer(line)]
                if nodes:
                    self.lines.append((time.monotonic(), nodes))
            self.offset = file.tell()

    def moving(self) -> bool:
        return bool(self.lines) and any(abs(rpm) > 300 for _, _, rpm in self.lines[-1][1])

    def still(self) -> bool:
        return bool(self.lines) and all(abs(rpm) < 5 for _, _, rpm in self.lines[-1][1])


def wait_for(condition, timeout: float, drives: DriveWatch, period: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        drives.read()
        value = condition()
        if value:
            return value
        time.sleep(period)
    return None


def active_again(restarts: int):
    def check():
        state = show("ActiveState", "NRestarts", "MainPID")
        return state if state["ActiveState"] == "active" and int(state["NRestarts"]) >= restarts else None

    return check


def blow(signal_name: str, restarts: int, drives: DriveWatch) -> dict:
    """Wait until the wheels turn, hit the agent's main process with ``signal_name``, then time
    the drives' standstill and the unit's restart."""
    observed: dict = {"moving_before": wait_for(drives.moving, 150.0, drives) is not None}
    pid = int(show("MainPID")["MainPID"])
    if pid <= 1:  # not running (kill 0 would hit this script's own process group)
        raise RuntimeError(f"{UNIT} has no main process to {signal_name}: {show('ActiveState', 'SubState')}")
    struck = time.monotonic()
    subprocess.run(["kill", f"-{signal_name}", str(pid)], check=True)
    if wait_for(drives.still, 60.0, drives):
        observed["wheels_still_after_s"] = round(drives.lines[-1][0] - struck, 2)
        observed["drive_states"] = drives.lines[-1][1]
    back = wait_for(active_again(restarts), 300.0, drives, period=0.5)
    observed["restarted"] = back is not None
    observed["restart_after_s"] = round(time.monotonic() - struck, 1)
    observed["result_before_restart"] = journal_result()
    observed["new_pid"] = back["MainPID"] if back else None
    return observed


def journal(lines: int) -> str:
    """The unit's last ``lines`` journal lines."""
    command = ["journalctl", "-u", UNIT, "-o", "short-monotonic", "--no-pager", "-n", str(lines)]
    return subprocess.run(command, capture_output=True, text=True).stdout


def journal_result() -> str:
    """How the last run of the unit ended, in systemd's words (from its journal)."""
    lines = journal(60).splitlines()
    reasons = [line for line in lines if "Failed with result" in line or "Watchdog timeout" in line]
    return reasons[-1] if reasons else ""


def main() -> int:
    results: dict = {}
    drives = DriveWatch(DRIVES_LOG)
    try:
        start = time.monotonic()
        started = systemctl("start", UNIT)
        results["start"] = {
            "returncode": started.returncode,
            "stderr": started.stderr[-2000:],
            "ready_after_s": round(time.monotonic() - start, 1),
            **show("ActiveState", "StatusText", "NRestarts"),
        }
        if started.returncode != 0:
            raise RuntimeError(f"systemctl start {UNIT} failed: {started.stderr.strip()}")
        first = show("WatchdogTimestampMonotonic")["WatchdogTimestampMonotonic"]
        time.sleep(10.0)
        later = show("ActiveState", "NRestarts", "WatchdogTimestampMonotonic", "StatusText")
        results["running"] = {**later, "watchdog_moved": later["WatchdogTimestampMonotonic"] != first}
        save(results)
        results["sigkill"] = blow("KILL", 1, drives)
        save(results)
        results["sigstop"] = blow("STOP", 2, drives)
        save(results)
        wait_for(drives.moving, 240.0, drives)
        stop = time.monotonic()
        stopped = systemctl("stop", UNIT)
        results["stop"] = {
            "returncode": stopped.returncode,
            "stop_s": round(time.monotonic() - stop, 2),
            **show("ExecMainStatus", "Result", "ActiveState"),
        }
        wait_for(drives.still, 30.0, drives)
        results["stop"]["drive_states"] = drives.lines[-1][1] if drives.lines else None
        ROBOT_FILE.write_text(ROBOT_FILE.read_text() + "\n[control]\nhorizon = -1\n")
        restarts_before = show("NRestarts")["NRestarts"]
        broken = systemctl("start", UNIT)
        time.sleep(8.0)  # RestartSec is 3 s: a restart would have come by now
        results["bad_config"] = {
            "returncode": broken.returncode,
            "restarts_before": restarts_before,
            **show("ActiveState", "Result", "NRestarts", "ExecMainStatus"),
            "journal": journal(5),
        }
    except Exception:
        results["error"] = traceback.format_exc()
    results["journal_tail"] = journal(150)
    results["done"] = True
    save(results)
    return 0


def save(results: dict) -> None:
    """What was seen so far (so a guest that dies early still tells how far it got)."""
    RESULTS.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    sys.exit(main())
