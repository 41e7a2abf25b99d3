"""The deployment's fleet on a LAN of network namespaces (:mod:`netns_helpers`): its files, its
hosts and a stand-in for its router, for ``tests/test_fleet_netns.py`` and
``bench/fault_campaign.py``.

Each robot and the base station is a host of its own, at the address the deployment gives it
(``deploy/robots/``: 192.168.50.11-13, the station at .1), and every agent runs with the
deployment's robot file: mutual TLS with certificates made by ``deploy/fleet-certificates.sh``
and the peer mesh of those files (or the router's clients). The hardware is swapped (``--sim``),
the camera model file the robot file names is written as the nominal model (``omni-calibrate
camera`` would write it on a robot), and the drives' host-heartbeat timeout is raised from the
files' 250 ms to :data:`HEARTBEAT_TIMEOUT_MS`: here three robots and their simulated hardware
share one two-core computer at normal priority, where each robot has a computer of its own and
the unit's SCHED_FIFO (a 130 ms stall of all three agents at the same instant was seen here).
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from localization.camera import CameraModel
from robot_agent.config.camera_file import camera_file_text

DEPLOY = Path(__file__).resolve().parent.parent / "deploy"
HOSTS = {"omni-1": "192.168.50.11", "omni-2": "192.168.50.12", "omni-3": "192.168.50.13", "base": "192.168.50.1"}
# (host, role, formation slot, robot file)
AGENTS = (
    ("omni-1", "leader", 0, "leader.toml"),
    ("omni-2", "follower", 1, "follower1.toml"),
    ("omni-3", "follower", 2, "follower2.toml"),
)
ROUTER = "tls/192.168.50.1:7447"
DEPLOYED_HEARTBEAT = "heartbeat_timeout_ms = 250"
HEARTBEAT_TIMEOUT_MS = 1000


def deployment(folder: Path, router: bool = False) -> Path:
    """The deployment's files in ``folder``: robot, station and fleet files as shipped (the drives'
    heartbeat timeout raised, see above), the fleet's
    certificates, and the nominal camera model. With ``router`` the robots and the station are
    switched to client mode against the base station's router, as the files' comments say."""
    for file in (DEPLOY / "robots").iterdir():
        shutil.copy(file, folder / file.name)
    for name in ("leader.toml", "follower1.toml", "follower2.toml"):
        path = folder / name
        text = path.read_text()
        assert DEPLOYED_HEARTBEAT in text, f"{name} no longer says {DEPLOYED_HEARTBEAT!r}"
        path.write_text(text.replace(DEPLOYED_HEARTBEAT, f"heartbeat_timeout_ms = {HEARTBEAT_TIMEOUT_MS}"))
    subprocess.run(
        [
            "bash",
            str(DEPLOY / "fleet-certificates.sh"),
            str(folder / "tls"),
            *(f"{name}={address}" for name, address in HOSTS.items()),
        ],
        check=True,
        capture_output=True,
        timeout=60,
    )
    (folder / "camera.toml").write_text(camera_file_text(CameraModel()))
    if router:
        for name in ("leader.toml", "follower1.toml", "follower2.toml", "station.toml"):
            path = folder / name
            text = path.read_text()
            start = text.index("[comms]")
            end = text.index("[comms.tls]")
            client = f'[comms]\nmode = "client"\nconnect = ["{ROUTER}"]\nmulticast_scouting = false\n\n'
            path.write_text(text[:start] + client + text[end:])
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
