"""Opening a CAN bus from a one-word spec: the one place that turns configuration into a bus.

Specs:

* ``socketcan:can0``, ``socketcan:vcan0``: a Linux SocketCAN interface. Its bitrate and restart
  policy belong to the operating system (``ip link`` or systemd-networkd, see ``deploy/``),
  not to this program.
* ``virtual:<name>``: python-can's in-process virtual bus; every bus opened on the same name in
  one process sees the others' frames (how the simulated drives and the driver meet). Opened as
  :class:`CopyingVirtualBus`: each receiver gets its own copy of a frame, made without
  ``copy.deepcopy`` (7.5 µs a frame there, 1.6 µs here; a simulated robot sends about 500
  frames a second).
* ``None`` or ``""``: python-can's own configuration (``CAN_INTERFACE``/``CAN_CHANNEL``
  environment variables, ``~/.canrc``, ``can.ini``), as python-can documents it.

With ``log`` every frame sent and received is also written by python-can's logger to a file,
``.log`` in candump format (readable by can-utils ``canplayer`` and by cantools) or any other
format python-can knows by extension.
"""

from __future__ import annotations

import copy
import logging
import queue
import time
from pathlib import Path

import can
from can.interfaces.virtual import VirtualBus

log = logging.getLogger(__name__)

INTERFACES = ("socketcan", "virtual")


class BusError(RuntimeError):
    """A bus that cannot be opened; the message names the spec and the reason in one line."""


def parse_spec(spec: str) -> tuple[str, str]:
    """(interface, channel) of ``interface:channel``; raises BusError for a malformed spec."""
    interface, separator, channel = spec.partition(":")
    if not separator or not channel:
        raise BusError(f"CAN spec {spec!r}: expected INTERFACE:CHANNEL, e.g. socketcan:can0 or virtual:sim")
    if interface not in INTERFACES:
        raise BusError(f"CAN spec {spec!r}: unknown interface {interface!r}; expected one of {', '.join(INTERFACES)}")
    return interface, channel


class CopyingVirtualBus(VirtualBus):
    """python-can's virtual bus whose :meth:`send` copies a frame for each receiver as python-can
    does (its own data buffer, timestamp, channel and ``is_rx``), but with ``copy.copy`` and a
    new ``bytearray`` instead of ``copy.deepcopy``. It shares python-can's channels: a plain
    ``can.Bus(interface="virtual")`` on the same name sees its frames and it theirs."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.send_at(msg, msg.timestamp if self.preserve_timestamps else time.time(), timeout)

    def send_at(self, msg: can.Message, timestamp: float, timeout: float | None = None) -> None:
        """:meth:`send` with the frame's instant on the bus given (wall clock [s], as python-can
        stamps frames): for a simulated device whose answer its thread sends late, but which on
        a real bus would be there at once (drivers.sim: a TxPDO at the instant of its sample)."""
        self._check_if_open()
        all_sent = True
        for bus_queue in self.channel:
            if bus_queue is self.queue and not self.receive_own_messages:
                continue
            msg_copy = copy.copy(msg)
            msg_copy.data = bytearray(msg.data)
            msg_copy.timestamp = timestamp
            msg_copy.channel = self.channel_id
            msg_copy.is_rx = bus_queue is not self.queue
            try:
                bus_queue.put(msg_copy, block=True, timeout=timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise can.CanOperationError("Could not send message to one or more recipients")


def open_bus(spec: str | None, *, receive_own_messages: bool = False) -> can.BusABC:
    """A python-can bus for ``spec`` (see the module docstring)."""
    try:
        if not spec:
            return can.Bus()
        interface, channel = parse_spec(spec)
        if interface == "virtual":
            return CopyingVirtualBus(channel=channel, receive_own_messages=receive_own_messages)
        return can.Bus(interface="socketcan", channel=channel, receive_own_messages=receive_own_messages)
    except BusError:
        raise
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
        where = spec or "python-can default configuration"
        raise BusError(f"CAN bus {where}: cannot open ({exc})") from None


class LoggedBus(can.BusABC):
    """A bus that writes every frame it sends or receives to a python-can log file."""

    def __init__(self, bus: can.BusABC, file: str | Path) -> None:
        self.inner = bus
        self._writer = can.Logger(str(file))
        super().__init__(channel=bus.channel_info)
        self.channel_info = f"{bus.channel_info} (logged to {file})"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)
        self._writer.on_message_received(msg)

    def _recv_internal(self, timeout: float | None):
        msg = self.inner.recv(timeout)
        if msg is not None:
            self._writer.on_message_received(msg)
        return msg, False

    def shutdown(self) -> None:
        try:
            self._writer.stop()
        finally:
            self.inner.shutdown()
            super().shutdown()


def open_logged_bus(spec: str | None, log_file: str | Path | None) -> can.BusABC:
    """:func:`open_bus`, wrapped to record all traffic into ``log_file`` when given."""
    bus = open_bus(spec)
    if log_file is None:
        return bus
    return LoggedBus(bus, log_file)
