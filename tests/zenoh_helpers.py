"""Loopback Zenoh sessions for tests: free ports, multicast off, always closed."""

from __future__ import annotations

import contextlib

from comms.session import SessionSettings, free_loopback_port, open_session

free_port = free_loopback_port  # the tests' short name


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
