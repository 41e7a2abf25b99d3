"""The fleet on a LAN of network namespaces, with the deployment's own files
(``tests/lan_fleet.py``: its hosts, mutual TLS, the drives' heartbeat timeout raised for a shared
two-core computer). These tests are about the network; the heartbeat's own tests are in
``test_agent_safety.py`` and, across processes on SocketCAN, ``test_hil_vcan.py``.

Checks: the formation runs across the LAN; cutting the leader's cable holds the followers within
the plan timeout and restoring it resumes the fleet; the station's ``omni-fleet estop`` stops
every robot; and behind the base station's router (``zenoh-router.json5``, robots as clients)
a dead router holds the followers, as the deployment's README says.

Needs root (``ip netns``); CI runs as root. Traffic stays inside the namespaces the test made.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from agent_helpers import finish, kill_all, read_until, rows, start
from lan_fleet import AGENTS, HOSTS, ROUTER_SCRIPT, deployment
from netns_helpers import Lan, lan_or_skip

pytestmark = [pytest.mark.netns, pytest.mark.timeout(240)]


@pytest.fixture
def lan():
    with lan_or_skip(HOSTS) as made:
        yield made


def start_agent(lan: Lan, folder: Path, host: str, role: str, slot: int, file: str, *extra: str) -> subprocess.Popen:
    """``omni-agent --sim`` with a deployment's robot file, inside ``host``'s namespace."""
    config = ("--config", str(folder / file), "--sim", "--log-dir", str(folder / "logs"))
    return start("--role", role, "--robot", str(slot), *config, *extra, wrapper=tuple(lan.command(host, [])))


def start_fleet(lan: Lan, folder: Path, duration: float) -> dict[int, subprocess.Popen]:
    return {
        slot: start_agent(lan, folder, host, role, slot, file, "--duration", str(duration))
        for host, role, slot, file in AGENTS
    }


def finish_fleet(processes: dict[int, subprocess.Popen], timeout: float) -> dict[int, str]:
    """Wait for every agent's end, require exit 0 of each; their outputs by slot."""
    results = {slot: finish(process, timeout=timeout) for slot, process in processes.items()}
    for slot, (code, output) in results.items():
        assert code == 0, f"robot {slot}:\n{output}"
    return {slot: output for slot, (_, output) in results.items()}


def stop_fleet(processes: dict[int, subprocess.Popen]) -> dict[int, str]:
    """SIGTERM every agent (a clean stop, exit 0) once a test has seen what it needs: the fleet's
    --duration is only the bound of the run."""
    for process in processes.values():
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
    return finish_fleet(processes, timeout=60)


def station(lan: Lan, folder: Path, *command: str) -> subprocess.CompletedProcess:
    argv = [sys.executable, "-m", "tools.fleet", "--config", str(folder / "base.toml"), *command]
    return subprocess.run(lan.command("base", argv), capture_output=True, text=True, timeout=60)


def running_rows(log: list[dict], after: float = -1e9, before: float = 1e9) -> list[dict]:
    return [row for row in log if row["state"] == "running" and after < row["t"] < before]


def wait_running(processes: dict[int, subprocess.Popen], seen: dict[int, list[str]]) -> None:
    for slot in (1, 2):
        read_until(processes[slot], "-> running", seen[slot])


def test_the_formation_runs_across_the_lan_a_cut_cable_holds_the_followers_and_they_resume(lan, tmp_path):
    folder = deployment(tmp_path)
    processes = start_fleet(lan, folder, 32.0)
    seen: dict[int, list[str]] = {1: [], 2: []}
    try:
        wait_running(processes, seen)
        time.sleep(10.0)
        lan.cut("omni-1")
        time.sleep(4.0)
        lan.restore("omni-1")
        time.sleep(4.5)  # resumed for 200 cycles or so; --duration 32 bounds the run
        stop_fleet(processes)
    finally:
        kill_all(processes.values())
    for slot in (1, 2):
        log = rows(folder / "logs", slot)
        waiting = [row for row in log if row["state"] == "waiting_for_leader" and row["t"] > log[0]["t"] + 5.0]
        assert waiting, f"robot {slot} never held for its leader"
        first_wait = waiting[0]["t"]
        # The formation across the LAN, in the 5 s before the cut (up to 250 cycles at 50 Hz; the
        # adaptive δ grows under load, and 198 were seen in CI's 4.5 s).
        before = running_rows(log, after=first_wait - 5.5, before=first_wait - 0.5)
        assert len(before) > 150, f"robot {slot} ran {len(before)} cycles in the 5 s before the cut"
        errors = sorted(math.hypot(*row["errors"][:2]) for row in before)
        assert errors[len(errors) // 2] < 0.03, f"robot {slot}: median tracking error {errors[len(errors) // 2]:.3f} m"
        # Within the plan timeout (0.5 s) of the last plan it had, plus a cycle.
        last_fresh = [row for row in log if row["t"] < first_wait and row["state"] == "running"][-1]
        assert first_wait - last_fresh["t"] < 0.5 + 0.1
        # Held: its commanded speed is zero while it waits, past the braking.
        held = [row for row in waiting if row["t"] > first_wait + 0.5]
        assert held and all(not any(row["wheel_setpoints"]) for row in held)
        resumed = running_rows(log, after=waiting[-1]["t"])
        assert len(resumed) > 100, f"robot {slot} ran {len(resumed)} cycles after the link came back"
    leader = rows(folder / "logs", 0)
    assert leader[-1]["desired_speed"] > 0.3  # the leader goes on at its speed with them


def test_the_stations_emergency_stop_stops_every_robot_across_the_lan(lan, tmp_path):
    folder = deployment(tmp_path)
    processes = start_fleet(lan, folder, 60.0)
    seen: dict[int, list[str]] = {1: [], 2: []}
    try:
        wait_running(processes, seen)
        time.sleep(3.0)
        stop = station(lan, folder, "estop")
        time.sleep(3.0)
        status = station(lan, folder, "status", "--once", "--wait", "2")
        outputs = stop_fleet(processes)
    finally:
        kill_all(processes.values())
    assert stop.returncode == 0, stop.stdout + stop.stderr
    for slot, output in outputs.items():
        assert "emergency stop" in output.lower(), f"robot {slot}:\n{output}"
        log = rows(folder / "logs", slot)
        stopped = [row for row in log if row["state"] == "stopped_by_command"]
        assert stopped and stopped[-1] is log[-1] and not any(log[-1]["wheel_setpoints"]), log[-1]
    assert status.returncode == 0 and status.stdout.count("stopped_by_command") >= 3, status.stdout + status.stderr


def test_behind_the_router_a_dead_router_holds_the_followers(lan, tmp_path):
    folder = deployment(tmp_path, router=True)
    router = subprocess.Popen(
        lan.command("base", [sys.executable, "-c", ROUTER_SCRIPT, str(folder / "zenoh-router.json5")]),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    processes = start_fleet(lan, folder, 22.0)
    seen: dict[int, list[str]] = {1: [], 2: []}
    try:
        assert router.stdout is not None and "router up" in router.stdout.readline()
        wait_running(processes, seen)
        time.sleep(4.0)
        os.killpg(router.pid, signal.SIGKILL)
        router.wait(10)
        time.sleep(4.0)  # plan timeout 0.5 s, follower timeout 0.5 s and the leader's braking; --duration bounds it
        stop_fleet(processes)
    finally:
        kill_all([*processes.values(), router])
    for slot in (1, 2):
        log = rows(folder / "logs", slot)
        assert len(running_rows(log)) > 100
        assert log[-1]["state"] == "waiting_for_leader", json.dumps(log[-1])
    leader = rows(folder / "logs", 0)
    assert leader[-1]["desired_speed"] == 0.0  # the leader waits for followers it no longer hears
