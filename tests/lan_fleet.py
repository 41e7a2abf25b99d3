"""The deployment's fleet on a LAN of network namespaces (:mod:`netns_helpers`): its files, its
hosts and a stand-in for its router, for ``tests/test_fleet_netns.py`` and
``bench/fault_campaign.py``.

Each robot and the base station is a host of its own, at the address its fleet inventory gives it
(``deploy/inventory.toml``: 192.168.50.11-13, the station at .1), and every agent runs with the
robot file the inventory makes for it (``omni-inventory``): mutual TLS with certificates made by
``deploy/fleet-certificates.sh --inventory`` and the peer mesh (or the router's clients). The
hardware is swapped (``--sim``), the camera model file the robot file names is written as the
nominal model (``omni-calibrate camera`` would write it on a robot), and the drives'
host-heartbeat timeout is raised from the files' 250 ms to :data:`HEARTBEAT_TIMEOUT_MS`: here
three robots and their simulated hardware share one two-core computer at normal priority, where
each robot has a computer of its own and the unit's SCHED_FIFO (a 130 ms stall of all three
agents at the same instant was seen here).
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from inventory_helpers import DEPLOY, INVENTORY, made_files

from localization.camera import CameraModel
from robot_agent.config.camera_file import camera_file_text
from tools.inventory import read_inventory

_SHIPPED = read_inventory(INVENTORY)
HOSTS = {member.name: member.address for member in (*_SHIPPED.robots, *_SHIPPED.stations)}
# (host, role, formation slot, robot file)
AGENTS = tuple((robot.name, robot.role, robot.id, f"{robot.name}.toml") for robot in _SHIPPED.robots)
ROUTER = f"tls/{_SHIPPED.stations[0].address}:{_SHIPPED.port}"
DEPLOYED_HEARTBEAT = "heartbeat_timeout_ms = 250"
HEARTBEAT_TIMEOUT_MS = 1000


def lab_inventory(folder: Path, text: str | None = None, network: str | None = None, formation: str = "paper") -> Path:
    """An inventory in ``folder/inventory`` beside the shipped templates and fleet file (that
    with the built-in ``formation``): the shipped inventory, or ``text``; ``network`` ("router")
    switches its network."""
    place = folder / "inventory"
    shutil.copytree(DEPLOY / "templates", place / "templates")
    fleet = (DEPLOY / "fleet.toml").read_text()
    assert 'builtin = "paper"' in fleet
    (place / "fleet.toml").write_text(fleet.replace('builtin = "paper"', f'builtin = "{formation}"'))
    inventory = text if text is not None else INVENTORY.read_text()
    if network is not None:
        assert 'network = "mesh"' in inventory
        inventory = inventory.replace('network = "mesh"', f'network = "{network}"')
    (place / "inventory.toml").write_text(inventory)
    return place / "inventory.toml"


def deployment(folder: Path, router: bool = False, inventory: Path | None = None) -> Path:
    """The files of a fleet in ``folder``, made from ``inventory`` (by default the shipped one;
    with ``router`` switched to the base station's router): robot, station and fleet files (the
    drives' heartbeat timeout raised, see above), the fleet's certificates, and the nominal
    camera model."""
    if inventory is None:
        inventory = lab_inventory(folder, network="router" if router else None)
    made_files(folder, inventory)
    for robot in read_inventory(inventory).robots:
        path = folder / f"{robot.name}.toml"
        text = path.read_text()
        assert DEPLOYED_HEARTBEAT in text, f"{path.name} no longer says {DEPLOYED_HEARTBEAT!r}"
        path.write_text(text.replace(DEPLOYED_HEARTBEAT, f"heartbeat_timeout_ms = {HEARTBEAT_TIMEOUT_MS}"))
    subprocess.run(
        ["bash", str(DEPLOY / "fleet-certificates.sh"), "--inventory", str(inventory), str(folder / "tls")],
        check=True,
        capture_output=True,
        timeout=60,
    )
    (folder / "camera.toml").write_text(camera_file_text(CameraModel()))
    router_file = folder / "zenoh-router.json5"
    router_file.write_text(router_file.read_text().replace("/etc/omniformation/tls", str(folder / "tls")))
    return folder


# A stand-in for zenohd: a Zenoh session in router mode from the deployment's router file.
ROUTER_SCRIPT = """
import sys, time, zenoh
session = zenoh.open(zenoh.Config.from_file(sys.argv[1]))
print("router up", flush=True)
while True:
    time.sleep(1)
"""
