"""Loopback Zenoh sessions for tests: free ports, multicast off, always closed."""

from __future__ import annotations

import contextlib
import socket

from comms.session import SessionSettings, open_session


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@contextlib.contextmanager
def session_pair():
    """(listening session, connecting session) on a fresh loopback port."""
    port = free_port()
    first = open_session(SessionSettings(listen=(f"tcp/127.0.0.1:{port}",)))
    try:
        second = open_session(SessionSettings(connect=(f"tcp/127.0.0.1:{port}",)))
        try:
            yield first, second, port
        finally:
            second.close()
    finally:
        first.close()
