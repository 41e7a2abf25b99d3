"""What ``tests/test_guest.py`` checks of the agent's systemd unit, run inside the guest's systemd.

The guest boots Debian's systemd with the project's ``deploy/systemd/omni-agent.service``
(``tests/vm/systemd_guest.py`` installs it) and the simulated drives in a unit of their own on
``can0`` (a vcan interface). This script runs as a oneshot unit after boot, drives ``systemctl``
as an operator would and writes what it saw to ``/scratch/systemd-checks.json`` (after every
step, so a guest that dies early still tells how far it got); the host test makes the asserts.
Then it powers the guest off.

Each start of the agent takes about two minutes under emulation, so the steps are ordered to
need few full starts:

1. ``start``: READY (``systemctl start`` of a Type=notify unit returns after it), the status
   text: held, "waiting for the start command", the wheels still; the watchdog pinged (its
   timestamp moves) without a restart; then the operator's ``omni-fleet start --robot 0``
   (typed again after a failure, up to :data:`START_TRIES` times: the host test reads why);
2. ``stop`` while the wheels turn: the unit stops within TimeoutStopSec with exit status 0
   (``Result=success``: systemd did not have to kill it) and the drives disabled;
3. ``restart``: started again, READY again, and held again (a clean stop too: only an
   operator's start moves a robot), until the next ``omni-fleet start``;
4. ``sigstop`` while the wheels turn: the watchdog fires and systemd kills the hung agent and
   schedules a restart; the drives stop by themselves (pre-operational, quick stop);
5. ``sigkill`` of that restarted agent once its main process runs: systemd restarts it again;
   then the unit is stopped;
6. ``follower_first``: the unit's robot made follower 1 (``/scratch/follower.toml``), started
   with no leader up: READY, and for a minute it waits (synchronizing), saying so in the
   journal now and then, with the same process and no restart;
7. ``leader_later``: the leader started beside it a minute later (``systemd-run``, ``--sim``:
   the can0 drives are the follower's);
8. ``fleet_start``: the operator's ``omni-fleet start --robot 0 --robot 1``, tried again while
   it says a robot is not ready yet (the follower synchronizing, then waiting for plans), until
   it starts both; the follower then runs; both are stopped;
9. ``bad_config``: a broken robot file: the agent exits 2 before it touches anything, and the
   unit is not restarted.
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
DRIVES_LOG = Path("/scratch/omni-drives.log")
RESULTS = Path("/scratch/systemd-checks.json")
ROBOT_FILE = Path("/etc/omniformation/robot.toml")
STATION_FILE = Path("/etc/omniformation/station.toml")  # written by tests/vm/systemd_guest.py
FOLLOWER_FILE = Path("/scratch/follower.toml")  # likewise: follower 1 on can0, the leader on loopback
LEADER_FILE = Path("/etc/omniformation/leader.toml")
LEADER_UNIT = "omni-leader.service"
PEER_WAIT_S = 60.0  # how long the follower waits alone before its leader comes
FLEET_START_S = 600.0  # from the leader's READY to a start that both robots take
STATUS = re.compile(r"node (\d+): (\S+) (\S+) (-?\d+) rpm")
START_TIMEOUT_S = 600.0  # a start under emulation takes about 2 minutes
MOVING_TIMEOUT_S = 150.0  # from READY to wheels at speed
START_TRIES = 3  # an operator's start typed again after a failure (operator_start_retried)
# The station's CPU while the unit's robot is alone: the third, idle until the boot-order check's
# leader. On the second, its start-up (Python 27 times slower here) starved the simulated drives
# there until their watch on the host's heartbeat failed (EMCY 0x8130; CI, a busy host).
STATION_CPU = 2


def show(*properties: str, unit: str = UNIT) -> dict[str, str]:
    output = subprocess.run(
        ["systemctl", "show", unit, *(f"--property={name}" for name in properties)],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    return dict(line.split("=", 1) for line in output.splitlines() if "=" in line)


def systemctl(*args: str, timeout: float = START_TIMEOUT_S) -> subprocess.CompletedProcess:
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

    def moving(self, reports: int = 5) -> bool:
        """The wheels were at speed in the last ``reports`` status lines (one is not enough: the
        slow agent goes in and out of holding, and a blow struck as it held finds them stopping)."""
        recent = self.lines[-reports:]
        return len(recent) == reports and all(any(abs(rpm) > 300 for _, _, rpm in nodes) for _, nodes in recent)

    def settled(self, nmt: str, state: str):
        """A condition: every wheel still, every drive in NMT state ``nmt`` and CiA 402 ``state``."""

        def check():
            if not self.lines:
                return None
            nodes = self.lines[-1][1]
            return nodes if all(n == nmt and s == state and abs(rpm) < 5 for n, s, rpm in nodes) else None

        return check

    def last(self) -> list | None:
        return self.lines[-1][1] if self.lines else None


def wait_for(condition, timeout: float, drives: DriveWatch, period: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        drives.read()
        value = condition()
        if value:
            return value
        time.sleep(period)
    return None


def journal(lines: int, unit: str = UNIT) -> str:
    """The unit's last ``lines`` journal lines: the agent's own output. systemd's messages about
    the unit go to the guest's console (its log target there), where the host test reads them."""
    command = ["journalctl", "-u", unit, "-o", "short-monotonic", "--no-pager", "-n", str(lines)]
    return subprocess.run(command, capture_output=True, text=True).stdout


def journal_of(pid: int, lines: int = 200) -> str:
    """The last ``lines`` journal lines of process ``pid`` (one run of a unit, not the ones before)."""
    command = ["journalctl", f"_PID={pid}", "-o", "short-monotonic", "--no-pager", "-n", str(lines)]
    return subprocess.run(command, capture_output=True, text=True).stdout


def start_unit() -> dict:
    started = time.monotonic()
    result = systemctl("start", UNIT)
    observed = {
        "returncode": result.returncode,
        "stderr": result.stderr[-2000:],
        "ready_after_s": round(time.monotonic() - started, 1),
        **show("ActiveState", "StatusText", "NRestarts"),
    }
    if result.returncode != 0:
        raise RuntimeError(f"systemctl start {UNIT} failed: {result.stderr.strip()}")
    return observed


def held_still(drives: DriveWatch, seconds: float = 5.0) -> dict:
    """What a robot that just came up shows: its status, and its wheels still for ``seconds``."""
    deadline = time.monotonic() + seconds
    turned = False
    while time.monotonic() < deadline:
        drives.read()
        turned = turned or any(abs(rpm) > 5 for _, nodes in drives.lines[-3:] for _, _, rpm in nodes)
        time.sleep(0.1)
    return {**show("StatusText"), "wheels_turned": turned}


def operator_start(robots: tuple[int, ...] = (0,), cpu: int = STATION_CPU) -> dict:
    """``omni-fleet start --robot 0`` from a station on the guest's loopback, as an operator
    types it, on the guest's CPU ``cpu``."""
    started = time.monotonic()
    command = ["taskset", "-c", str(cpu), sys.executable, "-m", "tools.fleet", "--config", str(STATION_FILE), "start"]
    command += [word for robot in robots for word in ("--robot", str(robot))]
    command += ["--max-state-age", "10"]  # the emulated loop takes up to a second a cycle
    result = subprocess.run([*command, "--wait", "60"], capture_output=True, text=True, timeout=400)
    observed = {
        "returncode": result.returncode,
        "output": (result.stdout + result.stderr)[-2000:],
        "after_s": round(time.monotonic() - started, 1),
    }
    if result.returncode != 0:  # what the robots said meanwhile (a refused command is logged)
        observed["journal"] = journal(60)
        if len(robots) > 1:
            observed["leader_journal"] = journal(40, LEADER_UNIT)
    return observed


def operator_start_retried(tries: int = START_TRIES) -> dict:
    """:func:`operator_start`, typed again (as an operator would) after a try that failed: the
    station's Python starts 27 times slower here, and a busy host made it miss its 3 s for the
    fleet clock. Every try is kept, and the unit's restarts meanwhile: the host test checks what
    the robot said of each try, and that it is the same agent that took the start."""
    restarts, pid = show("NRestarts")["NRestarts"], main_pid()
    attempts = []
    for _ in range(tries):
        attempts.append(operator_start())
        if attempts[-1]["returncode"] == 0:
            break
    same = show("NRestarts")["NRestarts"] == restarts and main_pid() == pid
    observed = {**attempts[-1], "tries": len(attempts), "failed": attempts[:-1], "same_agent": same}
    if not same:  # how the held agent ended (systemd's words are on the console)
        observed["ended_agent_journal"] = journal_of(pid, 40)
    return observed


def main_pid() -> int:
    pid = int(show("MainPID")["MainPID"])
    if pid <= 1:  # not running (kill 0 would hit this script's own process group)
        raise RuntimeError(f"{UNIT} has no main process: {show('ActiveState', 'SubState')}")
    return pid


def watchdog(seconds: float) -> dict:
    first = show("WatchdogTimestampMonotonic")["WatchdogTimestampMonotonic"]
    time.sleep(seconds)
    later = show("ActiveState", "NRestarts", "WatchdogTimestampMonotonic", "StatusText")
    return {**later, "watchdog_moved": later["WatchdogTimestampMonotonic"] != first}


def stop_at_speed(drives: DriveWatch) -> dict:
    observed: dict = {"moving_before": wait_for(drives.moving, MOVING_TIMEOUT_S, drives) is not None}
    stopping = time.monotonic()
    result = systemctl("stop", UNIT, timeout=120.0)
    observed.update(
        returncode=result.returncode,
        stop_s=round(time.monotonic() - stopping, 2),
        **show("ExecMainStatus", "Result", "ActiveState"),
    )
    observed["drive_states"] = wait_for(drives.settled("operational", "SWITCH_ON_DISABLED"), 30.0, drives)
    observed["last_drive_states"] = drives.last()
    return observed


def hang_at_speed(drives: DriveWatch) -> dict:
    """SIGSTOP the agent while the wheels turn; the watchdog must end it and systemd restart it."""
    observed: dict = {"moving_before": wait_for(drives.moving, MOVING_TIMEOUT_S, drives) is not None}
    restarts = int(show("NRestarts")["NRestarts"])
    pid = main_pid()
    struck = time.monotonic()
    subprocess.run(["kill", "-STOP", str(pid)], check=True)
    # The drives' own reaction to the lost host heartbeat (0x1029 = 0, 0x6007 = 3):
    stopped = wait_for(drives.settled("pre-operational", "QUICK_STOP_ACTIVE"), 60.0, drives)
    observed["drive_states"] = stopped
    observed["last_drive_states"] = drives.last()
    observed["drives_stopped_after_s"] = round(drives.lines[-1][0] - struck, 2) if stopped else None
    observed["restart_scheduled"] = wait_for(lambda: int(show("NRestarts")["NRestarts"]) > restarts, 120.0, drives)
    observed["restart_after_s"] = round(time.monotonic() - struck, 1)
    return observed


def kill_restarted(drives: DriveWatch, old_pid: int) -> dict:
    """SIGKILL the restarted agent as soon as its main process runs: systemd must restart it."""
    restarts = int(show("NRestarts")["NRestarts"])

    def new_main_pid():
        pid = int(show("MainPID")["MainPID"])
        return pid if pid > 1 and pid != old_pid else None

    pid = wait_for(new_main_pid, 180.0, drives, period=0.2)
    if pid is None:
        raise RuntimeError(f"no restarted main process of {UNIT}: {show('ActiveState', 'SubState')}")
    subprocess.run(["kill", "-KILL", str(pid)], check=True)
    again = wait_for(lambda: int(show("NRestarts")["NRestarts"]) > restarts, 60.0, drives, period=0.2)
    return {"killed_pid": pid, "restart_scheduled": again}


def follower_first() -> dict:
    """The unit's robot made follower 1 and started with no leader: READY, then a minute of
    waiting in the same process, without a restart, saying so in the journal."""
    ROBOT_FILE.write_text(FOLLOWER_FILE.read_text())
    observed: dict = {"start": start_unit(), "pid": main_pid()}
    process = show("ExecMainStartTimestampMonotonic")["ExecMainStartTimestampMonotonic"]
    time.sleep(PEER_WAIT_S)
    later = show("ActiveState", "SubState", "NRestarts", "StatusText", "ExecMainStartTimestampMonotonic")
    same = later["ExecMainStartTimestampMonotonic"] == process and main_pid() == observed["pid"]
    observed.update(later, same_process=same, journal=journal_of(observed["pid"], 30))
    return observed


def leader_later() -> dict:
    """The leader, started a minute after its follower (a transient unit; simulated hardware)."""
    started = time.monotonic()
    command = [
        "systemd-run", f"--unit={LEADER_UNIT}", "--property=Type=notify", "--property=NotifyAccess=main",
        # On a CPU of its own (the guest's third): beside the simulated drives, in CI, its
        # start-up starved them until their SDO answers and the heartbeat watch failed (EMCY
        # 0x8130), and at Nice=19 there it answered the fleet clock too late. On a robot the
        # leader is a computer of its own.
        "--property=CPUAffinity=2", "--property=TimeoutStartSec=900",
        "--property=KillSignal=SIGTERM",
        "--setenv=OMNIFORMATION_CACHE=/var/cache/omniformation", "--setenv=PYTHONUNBUFFERED=1",
        "/opt/omniformation/bin/omni-agent", "--config", str(LEADER_FILE), "--sim", "--start-stopped",
        "--log-dir", "/var/log/omni-leader",
    ]  # fmt: skip
    result = subprocess.run(command, capture_output=True, text=True, timeout=START_TIMEOUT_S)
    return {
        "returncode": result.returncode,
        "stderr": result.stderr[-2000:],
        "ready_after_s": round(time.monotonic() - started, 1),
        **show("ActiveState", "StatusText", unit=LEADER_UNIT),
    }


def fleet_start(drives: DriveWatch, follower: int) -> dict:
    """The operator's start of both robots, tried again while a robot is not ready yet; then the
    follower runs (its journal says so); then both are stopped."""
    attempts: list[dict] = []
    deadline = time.monotonic() + FLEET_START_S
    while time.monotonic() < deadline:
        attempts.append(operator_start((0, 1), cpu=1))  # the third CPU is the leader's now
        if attempts[-1]["returncode"] == 0:
            break
        time.sleep(10.0)
    started = bool(attempts) and attempts[-1]["returncode"] == 0
    # The unit's process now (a restart since the follower's start shows as NRestarts).
    running = started and wait_for(lambda: "-> running" in journal_of(main_pid()), 240.0, drives, period=2.0)
    observed = {
        "tries": len(attempts),
        "attempts": attempts[-3:],
        "started": started,
        "follower_running": bool(running),
        **show("NRestarts", "StatusText"),
        "journal": journal_of(follower, 30) if follower == main_pid() else journal(60),
        "leader_journal": journal(30, LEADER_UNIT),
    }
    observed["stop_follower"] = systemctl("stop", UNIT, timeout=120.0).returncode
    observed["stop_leader"] = systemctl("stop", LEADER_UNIT, timeout=120.0).returncode
    return observed


def bad_config() -> dict:
    text = ROBOT_FILE.read_text()
    assert "horizon = 20" in text, text
    ROBOT_FILE.write_text(text.replace("horizon = 20", "horizon = -1"))
    restarts_before = show("NRestarts")["NRestarts"]
    broken = systemctl("start", UNIT)
    time.sleep(6.0)  # RestartSec is 3 s: a restart would have come by now
    return {
        "returncode": broken.returncode,
        "restarts_before": restarts_before,
        **show("ActiveState", "Result", "NRestarts", "ExecMainStatus"),
        "journal": journal(8),
    }


def main() -> int:
    results: dict = {}
    drives = DriveWatch(DRIVES_LOG)
    steps = (
        ("start", start_unit),
        ("held", lambda: held_still(drives)),
        ("watchdog", lambda: watchdog(3.0)),
        ("operator_start", operator_start_retried),
        ("stop", lambda: stop_at_speed(drives)),
        ("restart", start_unit),
        ("held_again", lambda: held_still(drives)),
        ("operator_start_again", operator_start_retried),
        ("sigstop", lambda: {"pid": main_pid(), **hang_at_speed(drives)}),
        ("sigkill", lambda: kill_restarted(drives, results["sigstop"]["pid"])),
        ("stopped", lambda: {"returncode": systemctl("stop", UNIT, timeout=120.0).returncode}),
        ("follower_first", follower_first),
        ("leader_later", leader_later),
        ("fleet_start", lambda: fleet_start(drives, results["follower_first"]["pid"])),
        ("bad_config", bad_config),
    )
    try:
        for name, step in steps:
            results[name] = step()
            save(results)
    except Exception:
        results["error"] = traceback.format_exc()
    results["journal_tail"] = journal(150)
    results["done"] = True
    save(results)
    return 0


def save(results: dict) -> None:
    RESULTS.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    sys.exit(main())
