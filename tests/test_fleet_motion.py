"""An operator moves held robots: ``omni-fleet drive`` (keys, a dead-man, the emergency stop
throughout) and ``omni-fleet home`` (every robot back at its start pose, the robots kept apart),
on three simulated agents on loopback with a station beside them."""

from __future__ import annotations

import datetime
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
import tomllib

import pytest
from agent_helpers import EXAMPLES, kill_all, read_until, sim_agent
from test_fleet_tool import omni_fleet

from robot_agent.config.robot import load_fleet_config
from tools.readiness import start_poses
from tools.sim import write_configs

STALL_SIGNS = ("slow loop", "not localized")  # what a loop stalled for 0.5 s may pause a home for
OFF = {0: (-0.6, -0.6), 1: (-0.7, 0.3), 2: (-0.7, -0.3)}  # each robot this far from its start pose [m]


def newest(station, robot: int) -> dict:
    status = json.loads(omni_fleet(station, "status", "--json", "--wait", "1").stdout)
    return next(entry["state"] for entry in status["robots"] if entry["id"] == robot)


@pytest.fixture
def displaced_fleet(tmp_path):
    """Three agents held for the start, each put down 0.7-0.85 m from its start pose, and a
    station file: (agents, station, the start poses)."""
    fleet_table = tomllib.loads((EXAMPLES / "fleet.toml").read_text())
    files = write_configs(tmp_path, [0, 1, 2], fleet_table)
    listens = [tomllib.loads(files[robot].read_text())["comms"]["listen"][0] for robot in (0, 1, 2)]
    station = tmp_path / "station.toml"
    station.write_text(f'fleet = "fleet.toml"\noperator_id = 200\n[comms]\nconnect = {json.dumps(listens)}\n')
    fleet = load_fleet_config(tmp_path / "fleet.toml")
    starts = start_poses(fleet.path, fleet.formation)
    agents = {}
    for robot in (0, 1, 2):
        x, y, theta = starts[robot]
        dx, dy = OFF[robot]
        pose = f"{x + dx:.4f},{y + dy:.4f},{theta + 0.3:.4f}"
        role = "leader" if robot == 0 else "follower"
        options = ("--start-stopped", "--start-pose", pose, "--duration", "200")
        agents[robot] = sim_agent(role, robot, files[robot], *options)
    seen: list[str] = []
    try:
        for agent in agents.values():
            read_until(agent, "-> stopped_by_command (waiting for the start command)", seen)
        yield agents, station, starts
    finally:
        kill_all(agents.values())


def logged_at(line: str) -> datetime.datetime:
    """The local time an agent's log line was written (its first 23 characters)."""
    return datetime.datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f")


def drive(station, robot: int, keys: list[tuple[float, str]]) -> subprocess.Popen:
    """``omni-fleet drive ROBOT`` reading ``keys`` ((seconds to wait, text to type), in order)
    from a pipe, as a script types them."""
    process = subprocess.Popen(
        [sys.executable, "-m", "tools.fleet", "--config", str(station), "drive", str(robot)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )  # fmt: skip
    assert process.stdout is not None and process.stdin is not None
    banner = process.stdout.readline()
    if not banner.startswith("driving robot"):
        process.wait(timeout=30)
        raise AssertionError(banner + process.stdout.read())
    type_keys(process, keys)
    return process


def ended(process: subprocess.Popen) -> str:
    try:
        output, _ = process.communicate(timeout=30)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    return output


@pytest.mark.timeout(300)
def test_a_held_robot_is_driven_by_hand_then_all_go_home_and_start(displaced_fleet):
    agents, station, starts = displaced_fleet
    refused = omni_fleet(station, "start", "--wait", "5")
    assert refused.returncode == 1 and "start refused: 3 of 3 robots not ready" in refused.stderr, refused.stderr

    before = newest(station, 2)["pose"]
    # Forward for 1 s (a key each 0.1 s, as a held key repeats), then nothing for 1.5 s.
    process = drive(station, 2, [(0.1, "w")] * 10 + [(1.5, "x")])
    output = ended(process)
    assert process.returncode == 0, output
    assert "robot 2: manual" in output and output.rstrip().endswith("drive ended, the robot stays held"), output
    after = newest(station, 2)
    assert after["safety_state"] == "stopped_by_command"  # the dead-man: standing again by itself
    theta = before[2]
    along = (after["pose"][0] - before[0]) * math.cos(theta) + (after["pose"][1] - before[1]) * math.sin(theta)
    assert 0.1 < along < 0.4, (before, after["pose"])  # 0.2 m/s for about 1 s, forward

    home = omni_fleet(station, "home", "--wait", "5")
    assert home.returncode == 0, home.stdout + home.stderr
    assert home.stdout.strip().endswith("home: all 3 robots at their start poses, held for omni-fleet start")
    status = json.loads(omni_fleet(station, "status", "--json", "--wait", "1").stdout)
    for entry in status["robots"]:
        state = entry["state"]
        assert state["safety_state"] == "stopped_by_command", state
        assert math.dist(state["pose"][:2], starts[entry["id"]][:2]) < 0.05, (entry["id"], state["pose"])
    poses = {entry["id"]: entry["state"]["pose"] for entry in status["robots"]}
    assert min(math.dist(poses[a][:2], poses[b][:2]) for a, b in ((0, 1), (0, 2), (1, 2))) > 0.6

    started = omni_fleet(station, "start", "--wait", "10")
    assert started.returncode == 0, started.stdout + started.stderr
    read_until(agents[2], "-> running", [])


@pytest.mark.timeout(200)
def test_an_emergency_stop_ends_a_drive_and_refuses_the_next_keys(displaced_fleet):
    _, station, _ = displaced_fleet
    process = drive(station, 1, [(0.1, "a")] * 3)
    typing = threading.Thread(target=type_keys, args=(process, [(0.1, "a")] * 60 + [(0.1, "x")]))
    typing.start()  # keys go on, before the stop and after it
    try:
        estop = omni_fleet(station, "estop", "--robot", "1", "--wait", "5")
        assert estop.returncode == 0, estop.stdout + estop.stderr
        stopped = newest(station, 1)
    finally:
        typing.join()
    output = ended(process)
    assert "robot 1: manual (waiting for the start command)" in output, output
    assert "robot 1: stopped_by_command (emergency stop)" in output, output
    now = newest(station, 1)
    assert now["safety_state"] == "stopped_by_command" and now["held_for"] == "emergency stop"
    assert math.dist(now["pose"][:2], stopped["pose"][:2]) < 0.02  # not driven after the stop
    refused = drive_refused(station, 1)
    assert "robot 1: emergency stop latched: resume it first" in refused


def type_keys(process: subprocess.Popen, keys: list[tuple[float, str]]) -> None:
    for pause, text in keys:
        time.sleep(pause)
        try:
            process.stdin.write(text)
            process.stdin.flush()
        except (BrokenPipeError, ValueError):
            return


def drive_refused(station, robot: int) -> str:
    result = subprocess.run(
        [sys.executable, "-m", "tools.fleet", "--config", str(station), "drive", str(robot)],
        stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=60, start_new_session=True,
    )  # fmt: skip
    assert result.returncode == 1, result.stdout + result.stderr
    return result.stderr


@pytest.mark.timeout(300)
def test_home_waits_for_a_robot_whose_loop_stalls_on_its_way(displaced_fleet):
    """A loop that stalls (a slow phase of the machine, a stolen CPU) pauses a robot's home: it
    stands held until its loop keeps its pace again (and its pose is fresh again), then goes on.
    The station waits for it rather than calling the robot stopped. (The pause is a cycle or
    two: whether the station sees it is chance; test_manual shows what it prints when it
    does.)"""
    agents, station, _ = displaced_fleet
    home = subprocess.Popen(
        [sys.executable, "-m", "tools.fleet", "--config", str(station), "home", "--wait", "5"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and home.poll() is None:
            status = json.loads(omni_fleet(station, "status", "--json", "--wait", "1").stdout)
            moving = [entry["id"] for entry in status["robots"] if entry["state"]["safety_state"] == "manual"]
            if moving:
                break
        else:
            raise AssertionError("no robot set off for home")
        stalled = datetime.datetime.now()
        for agent in agents.values():  # every loop stalls for 0.5 s, mid-way
            os.kill(agent.pid, signal.SIGSTOP)
        time.sleep(0.5)
        for agent in agents.values():
            os.kill(agent.pid, signal.SIGCONT)
        output = ended(home)
    finally:
        for agent in agents.values():
            os.kill(agent.pid, signal.SIGCONT)
        if home.poll() is None:
            os.killpg(home.pid, signal.SIGKILL)
    assert home.returncode == 0, output
    kill_all(agents.values())
    journal = agents[moving[0]].stdout.read().splitlines()
    # The stall's first sign in the loop is chance: its own overrun ("slow loop"), or a pose
    # gone stale while the camera's thread stood still too ("not localized"). Either pauses it.
    paused = next(
        (
            i
            for i, line in enumerate(journal)
            if "manual -> stopped_by_command (home paused: " in line and logged_at(line) >= stalled
        ),
        None,
    )
    assert paused is not None, "\n".join(journal)
    assert any(f"home paused: {why}" in journal[paused] for why in STALL_SIGNS), journal[paused]
    assert any("-> manual (home by an operator)" in line for line in journal[paused:]), journal[paused:]
    assert output.strip().endswith("home: all 3 robots at their start poses, held for omni-fleet start"), output
