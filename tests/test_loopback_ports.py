"""The loopback ports of tests, benches and the simulation are ports no outgoing connection takes.

omni-sim picks a listening port for each robot, then starts the robots one after another; each
robot's session connects to the others, and every outgoing connection takes a source port from
the kernel's ephemeral range. A listening port picked from that same range (what binding port 0
gives) can be taken meanwhile: CI's `ten` failed to start once in eight runs with "Address
already in use" for a port the simulation had picked a second before.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from netns_helpers import lan_or_skip

from comms.session import ephemeral_ports, free_loopback_port

REPOSITORY = Path(__file__).resolve().parent.parent


@pytest.fixture
def lan():
    with lan_or_skip({"omni-1": "192.168.50.11"}) as made:
        yield made


@pytest.mark.netns
def test_a_picked_port_is_not_taken_by_the_outgoing_connections_made_after_it(lan):
    """In a namespace of its own whose ephemeral range is four ports, four connections take
    them all: a port picked before them must still be free to listen on."""
    script = textwrap.dedent(f"""
        import socket, sys
        sys.path.insert(0, {str(REPOSITORY)!r})
        from comms.session import free_loopback_port
        picked = free_loopback_port()
        server = socket.socket()
        server.bind(("127.0.0.1", 1500))
        server.listen()
        clients = [socket.create_connection(("127.0.0.1", 1500)) for _ in range(4)]
        listener = socket.socket()
        try:
            listener.bind(("127.0.0.1", picked))
            print("free", picked)
        except OSError as exc:
            print("taken", picked, exc)
    """)
    range_set = subprocess.run(
        lan.command("omni-1", ["sysctl", "-w", "net.ipv4.ip_local_port_range=40000 40003"]),
        capture_output=True, text=True, timeout=20,
    )  # fmt: skip
    assert range_set.returncode == 0, range_set.stderr
    run = subprocess.run(
        lan.command("omni-1", [sys.executable, "-c", script]), capture_output=True, text=True, timeout=60
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.startswith("free"), run.stdout


def test_picked_ports_lie_outside_this_machines_ephemeral_range():
    low, high = ephemeral_ports()
    ports = {free_loopback_port() for _ in range(50)}
    assert all(not low <= port <= high and port >= 10000 for port in ports), sorted(ports)
    assert len(ports) > 40  # drawn at random: parallel tests rarely draw the same
