"""Helpers for the CAN tests: polling, a cyclic 'control loop', a host that dies, a foreign master.

The tests run on python-can's ``virtual`` interface (a fresh channel per test) and again on
SocketCAN ``vcan0`` where the machine has it (``ip link add vcan0 type vcan``): in CI, inside a
QEMU guest (``tests/vm/``, ``tests/test_guest.py``), since the CI machines' kernel has no CAN.

Time bounds: the guest runs the rigs 9-22 times slower than its host (``tests/vm/slowness.py``
measures it in the same run and sets ``OMNI_SLOWNESS``). Every timeout of the rigs and every
bound of :func:`wait_until` is multiplied by :data:`SLOWNESS`, so a bound means the same amount
of work on every computer; it is 1 where nothing sets it.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
import uuid
from pathlib import Path

import can
import canopen
import numpy as np
import pytest

from drivers import cia402
from drivers.can_bus import open_bus
from drivers.cia402_drives import Cia402Bank
from drivers.epos import EposBank
from drivers.epos_settings import DEFAULT_DCF
from drivers.kinematics import WheelGearing
from drivers.sim import GENERIC_EDS, SimulatedDrives

VCAN = Path("/sys/class/net/vcan0").exists()
SLOWNESS = max(1.0, float(os.environ.get("OMNI_SLOWNESS", "1")))
GEARING = WheelGearing.uniform(12.0, 2000)
NO_VCAN = pytest.mark.skipif(
    not VCAN, reason="needs SocketCAN vcan0: runs in the QEMU guest of tests/test_guest.py (this kernel has no CAN)"
)
BUS_KINDS = ["virtual", pytest.param("vcan0", marks=[pytest.mark.vcan, NO_VCAN])]


def scaled(seconds: float) -> float:
    """A time bound for this computer: ``seconds`` on the host, times :data:`SLOWNESS`."""
    return seconds * SLOWNESS


# The drives' and the driver's heartbeat and feedback bounds in the rigs: 500 ms instead of the
# robot's 250 ms, because drives, driver and test share one Python process (and its GIL) with the
# rest of the suite on two cores; a stall of 250 ms there was seen under the full suite's load.
# The SDO and boot timeouts are the driver's defaults; all of them times SLOWNESS.
RIG_TIMEOUTS = dict(
    consumer_timeout_ms=round(500 * SLOWNESS),
    drive_timeout=scaled(0.5),
    feedback_timeout=scaled(0.5),
    sdo_timeout=scaled(0.5),
    boot_timeout=scaled(2.0),
)


# The drive backends every drive hazard runs on: maxon's EPOS4 (its DCF, rpm), and a generic CiA
# 402 drive (the generic EDS of drivers/data/, velocities in encoder increments per second, so
# that the unit conversion is exercised too).
DRIVE_MODELS = ("epos4", "cia402")
GENERIC_UNIT = "increments_per_s"


def new_bank(model: str, bus: can.BusABC, **options) -> Cia402Bank:
    """The driver of drive ``model`` (a key of :data:`DRIVE_MODELS`) on ``bus``, not started."""
    if model == "epos4":
        return EposBank(bus, **options)
    return Cia402Bank(bus, **{"dcf": GENERIC_EDS, "velocity_unit": GENERIC_UNIT, **options})


def new_drives(model: str, bus: can.BusABC, **options) -> SimulatedDrives:
    """Simulated drives of ``model`` on ``bus``, not started."""
    return SimulatedDrives(bus, model=model, velocity_unit=GENERIC_UNIT, **options)


def new_spec(kind: str) -> str:
    return f"virtual:{uuid.uuid4().hex}" if kind == "virtual" else "socketcan:vcan0"


def wait_until(condition, timeout: float = 2.0, period: float = 0.01, action=None) -> bool:
    """Poll ``condition`` (calling ``action`` each period) until it holds or ``timeout`` passes
    (times :data:`SLOWNESS`)."""
    deadline = time.monotonic() + scaled(timeout)
    while time.monotonic() < deadline:
        if action is not None:
            action()
        if condition():
            return True
        time.sleep(period)
    return condition()


def drive_for(bank: Cia402Bank, speeds, seconds: float, period: float = 0.01) -> None:
    """A control loop: ``read()`` and ``set_wheel_speeds(speeds)`` every ``period`` for ``seconds``."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        bank.read()
        bank.set_wheel_speeds(speeds)
        time.sleep(period)


@contextlib.contextmanager
def loop_running(bank: Cia402Bank, speeds, period: float = 0.01):
    """The control loop of :func:`drive_for` on a thread while the block runs, so that its host
    heartbeat goes on while the test does slow things beside it (SDO transfers of a foreign
    master, which on a loaded machine outlast the drives' heartbeat timeout)."""
    stop = threading.Event()

    def run() -> None:
        while not stop.is_set():
            bank.read()
            bank.set_wheel_speeds(speeds)
            stop.wait(period)

    thread = threading.Thread(target=run, name="test control loop", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(5.0)


def reaches(bank: Cia402Bank, speeds, timeout: float = 1.0) -> bool:
    """Drive at ``speeds`` [rad/s] until the feedback is within 2 % of them (True), for at most
    ``timeout`` (times :data:`SLOWNESS`): a fixed time at speed would depend on the loop's pace."""

    def reached() -> bool:
        return bool(np.allclose(bank.read().speeds, speeds, rtol=0.02))

    return wait_until(reached, timeout, action=lambda: bank.set_wheel_speeds(speeds))


def standstill(drives, threshold_rpm: float = 5.0) -> bool:
    return bool(np.all(np.abs(drives.motor_velocities()) < threshold_rpm))


def crash(bank: Cia402Bank) -> None:
    """The host process dies: no close(), nothing more on the bus from it (periodic tasks included)."""
    bank.bus.stop_all_periodic_tasks()
    if bank.network.notifier is not None:
        bank.network.notifier.stop(1.0)
    bank.bus.shutdown()


class ForeignMaster:
    """A second CANopen master on the bus (canopen ``RemoteNode`` with maxon's DCF): an operator's
    tool, a misbehaving peer, or the test itself poking a drive the way the world would."""

    def __init__(self, spec: str) -> None:
        self.bus = open_bus(spec)
        self.network = canopen.Network(self.bus)
        self.network.NOTIFIER_CYCLE = 0.1
        self.network.connect()
        self._nodes: dict[int, canopen.RemoteNode] = {}

    def node(self, node_id: int, dcf: Path = DEFAULT_DCF) -> canopen.RemoteNode:
        """A RemoteNode for ``node_id`` described by ``dcf`` (maxon's unless told another; the
        first call for a node decides)."""
        if node_id not in self._nodes:
            node = self.network.add_node(node_id, str(dcf))
            node.sdo.RESPONSE_TIMEOUT = scaled(0.5)  # canopen's default: 0.3 s
            self._nodes[node_id] = node
        return self._nodes[node_id]

    def reset_communication(self, node_id: int, timeout: float = 1.0) -> None:
        """NMT reset communication of ``node_id`` and wait for its boot-up message. Listening
        starts before the command goes out (canopen's ``wait_for_bootup`` after the command
        misses a boot-up that comes first, as on a loaded computer)."""
        booted = threading.Event()

        def on_heartbeat(_can_id: int, data: bytes, _timestamp: float) -> None:
            if data[:1] == b"\x00":
                booted.set()

        self.network.subscribe(cia402.HEARTBEAT_BASE + node_id, on_heartbeat)
        try:
            self.node(node_id).nmt.send_command(cia402.NMT_RESET_COMMUNICATION)
            if not booted.wait(scaled(timeout)):
                raise AssertionError(
                    f"node {node_id}: no boot-up within {scaled(timeout):.1f} s of NMT reset communication"
                )
        finally:
            self.network.unsubscribe(cia402.HEARTBEAT_BASE + node_id, on_heartbeat)

    def send(self, can_id: int, data: bytes = b"", **flags) -> None:
        self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False, **flags))

    def close(self) -> None:
        if self.network.notifier is not None:
            self.network.notifier.stop(1.0)
        self.bus.shutdown()
