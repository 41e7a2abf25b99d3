"""A lab's day with a fleet of four robots (not the paper's three), on a LAN of network namespaces,
in the order of ``deploy/README.md``'s checklist: one inventory; each robot and the base station
installed by ``deploy/install.sh`` into a prefix of its own; the certificates made from the
inventory; the agents started by their unit's own command line (only the hardware swapped for
the simulation, ``OPTIONS=--sim`` in ``agent.env``) in a random order; nobody moving until the
start; a start refused while one robot is placed 1 m off, naming it, and accepted once it is told
where it stands; the formation running; an emergency stop and a resume; and ``omni-fleet home``
bringing all four back to their start poses, no two robots ever closer than their contact
distance.

Needs root (``ip netns``); CI runs as root. Traffic stays inside the namespaces the test made.
"""

from __future__ import annotations

import json
import math
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from agent_helpers import kill_all, read_until, rows
from inventory_helpers import inventory_text
from lan_fleet import DEPLOYED_HEARTBEAT, HEARTBEAT_TIMEOUT_MS, lab_inventory
from netns_helpers import Lan, lan_or_skip
from test_deploy import copy_source, install, read_env_file, seed_environment, unit_command

from localization.camera import CameraModel
from robot_agent.config.camera_file import camera_file_text
from robot_agent.config.robot import load_fleet_config
from tools.readiness import start_poses

pytestmark = [pytest.mark.netns, pytest.mark.timeout(900)]

ROBOTS = [("omni-1", "192.168.50.11"), ("omni-2", "192.168.50.12"), ("omni-3", "192.168.50.13")]
ROBOTS.append(("omni-4", "192.168.50.14"))
STATION = ("base", "192.168.50.1", 200)
HOSTS = {**dict(ROBOTS), STATION[0]: STATION[1]}
HELD = "-> stopped_by_command (waiting for the start command)"


@pytest.fixture
def lan():
    with lan_or_skip(HOSTS) as made:
        yield made


def installed_lab(folder: Path) -> dict[str, Path]:
    """Each member of the inventory installed into its own prefix by install.sh, with its
    certificates and (on a robot) the camera model the checklist adds before the first start."""
    inventory = lab_inventory(folder, inventory_text(ROBOTS, [STATION]), formation="four")
    check = subprocess.run(
        [sys.executable, "-m", "tools.inventory", "--inventory", str(inventory), "check"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert check.returncode == 0 and "4 robots, formation 'four'" in check.stdout, check.stdout + check.stderr
    source = copy_source(folder / "source")
    tls = folder / "fleet-tls"
    made = subprocess.run(
        ["bash", str(source / "deploy/fleet-certificates.sh"), "--inventory", str(inventory), str(tls)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert made.returncode == 0, made.stderr
    prefixes = {}
    for name in [*dict(ROBOTS), STATION[0]]:
        prefix = folder / name
        seed_environment(prefix)
        kind = "--station" if name == STATION[0] else "--robot"
        result = install(source, prefix, kind, name, "--inventory", str(inventory))
        assert result.returncode == 0, result.stdout + result.stderr
        etc = prefix / "etc/omniformation"
        for file in ("fleet-ca.pem", f"{name}.pem", f"{name}.key"):
            (etc / "tls" / file).write_bytes((tls / file).read_bytes())
        if kind == "--robot":
            (etc / "camera.toml").write_text(camera_file_text(CameraModel()))
            # Four robots and their simulated hardware share this computer (lan_fleet.py's reason).
            robot = etc / "robot.toml"
            assert DEPLOYED_HEARTBEAT in robot.read_text()
            robot.write_text(
                robot.read_text().replace(DEPLOYED_HEARTBEAT, f"heartbeat_timeout_ms = {HEARTBEAT_TIMEOUT_MS}")
            )
            (etc / "agent.env").write_text((etc / "agent.env").read_text().replace("OPTIONS=", "OPTIONS=--sim"))
        prefixes[name] = prefix
    return prefixes


def unit_start(lan: Lan, name: str, prefix: Path, logs: Path) -> subprocess.Popen:
    """The agent as its installed unit starts it (ExecStart= with agent.env's OPTIONS), in its
    host's namespace. The run log goes to the test's folder instead of /var/log, and
    --lock-memory is left out (four agents locking their memory on one test machine; the unit's
    real start, with it, is the systemd guest's test)."""
    etc = prefix / "etc/omniformation"
    command = unit_command(
        prefix / "etc/systemd/system/omni-agent.service", "ExecStart", read_env_file(etc / "agent.env")
    )
    assert "--start-stopped" in command and command[-1] == "--sim", command
    command = [word for word in command if word != "--lock-memory"]
    command[command.index("--log-dir") + 1] = str(logs)
    return subprocess.Popen(
        lan.command(name, command),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


def station(lan: Lan, prefix: Path, *command: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """The station's installed omni-fleet, finding its station file by itself."""
    argv = [str(prefix / "usr/local/bin/omni-fleet"), *command]
    return subprocess.run(lan.command(STATION[0], argv), capture_output=True, text=True, timeout=timeout)


def closest_approach(logs: Path, robots: list[int]) -> tuple[float, tuple[int, int], float]:
    """The least distance between two robots' true positions over the whole day [m], which two,
    and when (fleet clock [s]): each robot's log interpolated at the other's times."""
    tracks = {}
    for robot in robots:
        log = [row for row in rows(logs, robot) if row.get("true")]
        tracks[robot] = (np.array([row["t"] for row in log]), np.array([row["true"][:2] for row in log]))
    best = (math.inf, (-1, -1), 0.0)
    for a in robots:
        for b in robots:
            if b <= a:
                continue
            times, here = tracks[a]
            other_times, there = tracks[b]
            inside = (times >= other_times[0]) & (times <= other_times[-1])
            x = np.interp(times[inside], other_times, there[:, 0])
            y = np.interp(times[inside], other_times, there[:, 1])
            distances = np.hypot(here[inside, 0] - x, here[inside, 1] - y)
            if distances.size and distances.min() < best[0]:
                index = int(distances.argmin())
                best = (float(distances.min()), (a, b), float(times[inside][index]))
    return best


def test_four_robots_from_one_inventory_are_installed_started_placed_run_stopped_and_brought_home(lan, tmp_path):
    prefixes = installed_lab(tmp_path)
    logs = tmp_path / "logs"
    base = prefixes[STATION[0]]
    order = [name for name, _ in ROBOTS]
    seed = random.randrange(1 << 30)
    random.Random(seed).shuffle(order)
    agents: dict[int, subprocess.Popen] = {}
    seen: list[str] = []
    try:
        for name in order:  # any order, a second or two apart
            agents[[robot for robot, _ in ROBOTS].index(name)] = unit_start(lan, name, prefixes[name], logs)
            time.sleep(random.Random(seed + len(agents)).uniform(0.0, 2.0))
        for agent in agents.values():
            read_until(agent, HELD, seen)
        time.sleep(2.0)  # held: nobody moves, whoever came up first

        fleet = load_fleet_config(prefixes["omni-1"] / "etc/omniformation/fleet.toml")
        x, y, theta = start_poses(fleet.path, fleet.formation)[3]
        wrong = station(lan, base, "place", "3", f"{x + 1.0:.4f},{y:.4f},{theta:.4f}", "--wait", "10")
        assert wrong.returncode == 0, wrong.stdout + wrong.stderr
        refused = station(lan, base, "start", "--wait", "5")
        assert refused.returncode == 1, refused.stdout + refused.stderr
        lines = refused.stderr.strip().splitlines()
        assert lines[-1] == "omni-fleet: start refused: 1 of 4 robots not ready", refused.stderr
        # Robot 3 alone (1 m off its start pose, or its camera not agreeing with where it was told).
        assert len(lines) == 2 and lines[0].startswith("omni-fleet: robot 3: "), refused.stderr
        right = station(lan, base, "place", "3", f"{x:.4f},{y:.4f},{theta:.4f}", "--wait", "10")
        assert right.returncode == 0, right.stdout + right.stderr
        started = station(lan, base, "start", "--wait", "10")
        assert started.returncode == 0, started.stdout + started.stderr
        for robot in (1, 2, 3):
            read_until(agents[robot], "-> running", seen)
        time.sleep(12.0)  # the formation, through the diamond towards the file

        stopped = station(lan, base, "estop", "--wait", "10")
        assert stopped.returncode == 0, stopped.stdout + stopped.stderr
        time.sleep(2.0)
        status = json.loads(station(lan, base, "status", "--json", "--wait", "2").stdout)
        assert {entry["state"]["safety_state"] for entry in status["robots"]} == {"stopped_by_command"}, status
        resumed = station(lan, base, "resume", "--wait", "10")
        assert resumed.returncode == 0, resumed.stdout + resumed.stderr
        time.sleep(4.0)
        paused = station(lan, base, "stop", "--wait", "10")
        assert paused.returncode == 0, paused.stdout + paused.stderr
        home = station(lan, base, "home", "--wait", "10", timeout=400)
        assert home.returncode == 0, home.stdout + home.stderr
        status = json.loads(station(lan, base, "status", "--json", "--wait", "2").stdout)
        for agent in agents.values():
            agent.send_signal(signal.SIGTERM)
        outputs = {robot: agent.communicate(timeout=60)[0] for robot, agent in agents.items()}
    finally:
        kill_all(agents.values())
    for robot, agent in agents.items():
        assert agent.returncode == 0, f"robot {robot} (order {order}, seed {seed}):\n{outputs[robot][-3000:]}"

    starts = start_poses(fleet.path, fleet.formation)
    for robot in range(4):
        log = rows(logs, robot)
        first_running = next(index for index, row in enumerate(log) if row["state"] == "running")
        # Until the start command nothing moved: every setpoint before it zero.
        assert all(not any(row["wheel_setpoints"]) for row in log[:first_running]), f"robot {robot} moved"
        running = [row for row in log if row["state"] == "running"]
        assert len(running) > 300, f"robot {robot} ran {len(running)} cycles"
        if robot:
            errors = sorted(math.hypot(*row["errors"][:2]) for row in running)
            assert errors[len(errors) // 2] < 0.03, (
                f"robot {robot}: median tracking error {errors[len(errors) // 2]:.3f}"
            )
        assert any(row["state"] == "manual" for row in log), f"robot {robot} was not driven home"
        # Home: its true pose at the end within 5 cm of its start pose.
        end = log[-1]["true"]
        assert math.hypot(end[0] - starts[robot][0], end[1] - starts[robot][1]) < 0.05, (robot, end, starts[robot])
    entries = {entry["id"]: entry["state"] for entry in status["robots"]}
    assert sorted(entries) == [0, 1, 2, 3]
    contact = 2 * fleet.limits.robot_radius
    distance, pair, when = closest_approach(logs, [0, 1, 2, 3])
    assert distance > contact, f"robots {pair} came {distance:.2f} m close at t = {when:.1f} s (contact {contact} m)"
