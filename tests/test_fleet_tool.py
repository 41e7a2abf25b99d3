"""omni-fleet: status and commands against running agents (simulated hardware, loopback Zenoh)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest
from agent_helpers import EXAMPLES, configs, sim_agent
from zenoh_helpers import free_port

from comms.session import SessionSettings
from tools import fleet


def edit(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def omni_fleet(config, *arguments: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "tools.fleet", "--config", str(config), *arguments],
        capture_output=True,
        text=True,
        timeout=60,
        start_new_session=True,
    )


@pytest.fixture
def fleet_running(tmp_path):
    """A leader and follower 1 running (simulated), with their robot files, in a full mesh as
    on the robots (deploy/robots): each listens on its own port and the leader connects to the
    follower too, so a tool beside either one reaches both."""
    leader, follower = configs(tmp_path)
    port = free_port()
    leader.write_text(edit(leader.read_text(), "connect = []", f'connect = ["tcp/127.0.0.1:{port}"]'))
    follower.write_text(edit(follower.read_text(), "listen = []", f'listen = ["tcp/127.0.0.1:{port}"]'))
    processes = [sim_agent("leader", 0, leader, "--duration", "40")]
    processes.append(sim_agent("follower", 1, follower, "--duration", "40"))
    try:
        for process in processes:  # wait until each one's control loop runs
            for line in process.stdout:
                if "-> running" in line or "-> waiting_for_leader" in line:
                    break
        yield leader, follower
    finally:
        for process in processes:
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGKILL)
            process.wait(10)
            process.stdout.close()


def test_status_commands_and_confirmations(fleet_running):
    leader, follower = fleet_running
    # From the follower's robot file: the tool runs beside that robot's agent (listening on nothing).
    status = omni_fleet(follower, "status", "--once", "--wait", "3")
    assert status.returncode == 0, status.stderr
    lines = status.stdout.splitlines()
    assert any(line.startswith("robot 0  leader") for line in lines), status.stdout
    assert any(line.startswith("robot 1  follower") for line in lines), status.stdout

    stop = omni_fleet(leader, "estop", "--wait", "5")
    assert stop.returncode == 0, stop.stdout + stop.stderr
    assert "robot 0: stopped_by_command" in stop.stdout and "robot 1: stopped_by_command" in stop.stdout

    resume = omni_fleet(follower, "resume", "--robot", "0", "--wait", "5")
    assert resume.returncode == 0, resume.stdout + resume.stderr
    assert resume.stdout.startswith("robot 0: ") and "robot 1" not in resume.stdout

    absent = omni_fleet(leader, "stop", "--robot", "7", "--wait", "1")
    assert absent.returncode == 1
    assert absent.stderr.strip() == "omni-fleet: robot 7 did not confirm stop within 1 s"


def test_nobody_there_and_bad_input_are_one_line(tmp_path):
    leader, _ = configs(tmp_path)
    alone = omni_fleet(leader, "estop", "--wait", "0.5")
    assert alone.returncode == 1 and alone.stderr.strip() == (
        "omni-fleet: emergency_stop sent, but no robot of fleet 'lab' was heard within 0.5 s"
    )
    (tmp_path / "broken.toml").write_text("fleet = 'fleet.toml'\n[comms]\nmode = 'router'\n")
    broken = omni_fleet(tmp_path / "broken.toml", "status", "--once")
    assert broken.returncode == 2
    assert broken.stderr.startswith(f"omni-fleet: {tmp_path / 'broken.toml'}: comms.mode")
    assert len(broken.stderr.strip().splitlines()) == 1
    assert omni_fleet(leader, "status", "--wait", "-1").returncode == 2


def test_a_station_file_and_the_observer_session():
    settings = SessionSettings(listen=("tcp/127.0.0.1:7448",), connect=("tcp/127.0.0.1:7447",))
    observer = settings.observer()
    assert observer.listen == () and observer.connect == ("tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448")


def test_a_station_file_names_the_fleet_and_the_network(tmp_path):
    (tmp_path / "fleet.toml").write_text((EXAMPLES / "fleet.toml").read_text())
    (tmp_path / "station.toml").write_text(
        'fleet = "fleet.toml"\n[comms]\nmode = "client"\nconnect = ["tcp/127.0.0.1:7447"]\n'
    )
    station = fleet.load_station_config(tmp_path / "station.toml")
    assert station.fleet == "lab" and station.comms.mode == "client" and station.comms.listen == ()
