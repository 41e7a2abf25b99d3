"""Preflight checks of a robot's CAN side that need no drive to be started (``omni-doctor``).

* :func:`interface_status`: a SocketCAN interface as the kernel reports it (``ip -details
  -json link show``): up or down, its kind (``can`` or ``vcan``), the CAN controller's state
  (ERROR-ACTIVE … BUS-OFF) and its bitrate, which belong to the operating system, not to this
  program (:mod:`drivers.can_bus`).
* :func:`master_traffic`: whether another master drives the bus now (SYNC, NMT commands, RxPDOs
  to the drives, a host heartbeat): a running agent. A check that resets the drives' communication
  must not run then, or a robot in motion would lose its PDOs.

The drives themselves are inspected by :meth:`drivers.epos.EposBank.inspect`.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass

import can

from drivers import cia402
from drivers.can_bus import parse_spec

# The CAN controller states of ``ip -details link show`` (iproute2's iplink_can.c).
HEALTHY_CAN_STATES = ("ERROR-ACTIVE", "ERROR-WARNING")


@dataclass(frozen=True)
class InterfaceStatus:
    """A SocketCAN interface as the kernel reports it.

    Attributes:
        name: the interface (``can0``).
        exists: the kernel has it.
        up: its UP flag is set (administratively up; a vcan's operstate stays UNKNOWN).
        kind: ``can`` (a controller), ``vcan``, or another link kind; None when unknown.
        can_state: the controller's state (ERROR-ACTIVE, ERROR-WARNING, ERROR-PASSIVE, BUS-OFF,
            STOPPED); None for a vcan.
        bitrate: [bit/s]; None for a vcan or when not configured.
    """

    name: str
    exists: bool
    up: bool = False
    kind: str | None = None
    can_state: str | None = None
    bitrate: int | None = None

    @property
    def problem(self) -> str | None:
        """What keeps the drives from being reached through it, in one line (None: nothing)."""
        if not self.exists:
            return f"no interface {self.name} (is the CAN adapter plugged in and its driver loaded?)"
        if not self.up:
            return f"{self.name} is down: ip link set {self.name} up type can bitrate 1000000 (deploy/README.md)"
        if self.kind == "can" and self.can_state not in HEALTHY_CAN_STATES:
            return f"{self.name}'s controller is {self.can_state}: check termination, wiring and bitrate"
        if self.kind == "can" and not self.bitrate:
            return f"{self.name} has no bitrate set"
        return None

    def describe(self) -> str:
        """One line for a report: the kind, the state and the bitrate as far as they are known."""
        parts = [self.name, "up" if self.up else "down"]
        if self.kind is not None:
            parts.append(f"({self.kind})")
        if self.can_state is not None:
            parts.append(self.can_state)
        if self.bitrate:
            parts.append(f"{self.bitrate} bit/s")
        return " ".join(parts)


def parse_ip_link(name: str, output: str) -> InterfaceStatus:
    """An :class:`InterfaceStatus` from the output of ``ip -details -json link show dev NAME``."""
    try:
        links = json.loads(output or "[]")
    except json.JSONDecodeError:
        links = []
    link = next((entry for entry in links if isinstance(entry, dict) and entry.get("ifname") == name), None)
    if link is None:
        return InterfaceStatus(name, exists=False)
    info = link.get("linkinfo") or {}
    data = info.get("info_data") or {}
    bitrate = (data.get("bittiming") or {}).get("bitrate")
    return InterfaceStatus(
        name,
        exists=True,
        up="UP" in (link.get("flags") or ()),
        kind=info.get("info_kind"),
        can_state=data.get("state"),
        bitrate=int(bitrate) if isinstance(bitrate, int) else None,
    )


def interface_status(spec: str) -> InterfaceStatus | None:
    """The kernel's view of the SocketCAN interface of ``spec`` (``socketcan:can0``); None for an
    interface that has no kernel side (python-can's ``virtual``). Raises RuntimeError when
    iproute2's ``ip`` is missing."""
    interface, channel = parse_spec(spec)
    if interface != "socketcan":
        return None
    ip = shutil.which("ip") or shutil.which("ip", path="/usr/sbin:/sbin")
    if ip is None:
        raise RuntimeError("iproute2's ip is not installed (apt install iproute2)")
    result = subprocess.run(
        [ip, "-details", "-json", "link", "show", "dev", channel], capture_output=True, text=True, timeout=10
    )
    return parse_ip_link(channel, result.stdout if result.returncode == 0 else "")


def master_traffic(bus: can.BusABC, node_ids: Sequence[int], seconds: float) -> str | None:
    """Listen for ``seconds``: the first frame that only a master driving these drives sends
    (a SYNC, an NMT command, an RxPDO to one of ``node_ids``, a host heartbeat: a heartbeat from
    a node id that is not one of the drives), named in one line; None when the bus is quiet."""
    rx_pdos = {base + node_id for base in cia402.RPDO_BASES for node_id in node_ids}
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        frame = bus.recv(timeout=left)
        if frame is None or frame.is_error_frame or frame.is_extended_id:
            continue
        can_id = frame.arbitration_id
        if can_id == cia402.SYNC_COB_ID and not frame.data:
            return "SYNC frames"
        if can_id == cia402.NMT_COB_ID:
            return "NMT commands"
        if can_id in rx_pdos:
            return f"RxPDOs to node {can_id & 0x7F}"
        is_heartbeat = cia402.HEARTBEAT_BASE < can_id <= cia402.HEARTBEAT_BASE + 0x7F
        if is_heartbeat and (can_id & 0x7F) not in node_ids:
            return f"a heartbeat from node {can_id & 0x7F} (a host)"
    return None
