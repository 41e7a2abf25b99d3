"""systemd notifications (sd_notify): READY=1, WATCHDOG=1, STOPPING=1, STATUS=...; no-ops without NOTIFY_SOCKET."""

from __future__ import annotations

import contextlib
import os
import socket


class Notifier:
    """Sends ``sd_notify`` datagrams to the socket systemd names in ``NOTIFY_SOCKET``."""

    def __init__(self, address: str | None = None) -> None:
        address = address if address is not None else os.environ.get("NOTIFY_SOCKET")
        self._address = None
        self._socket = None
        if address:
            self._address = "\0" + address[1:] if address.startswith("@") else address
            self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)

    def notify(self, **fields: str) -> None:
        """E.g. ``notify(READY="1", STATUS="running")``."""
        if self._socket is None or self._address is None:
            return
        message = "\n".join(f"{key}={value}" for key, value in fields.items()).encode()
        with contextlib.suppress(OSError):  # systemd went away: nothing to tell
            self._socket.sendto(message, self._address)

    def close(self) -> None:
        if self._socket is not None:
            self._socket.close()
