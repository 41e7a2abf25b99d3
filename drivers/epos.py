"""The driver of the three Maxon EPOS4 wheel drives, over CANopen (``canopen`` on python-can).

Start (``start()``), in the order CiA 301/402 and the EPOS4 firmware want:

1. NMT reset communication to all drives, then wait for each boot-up message (a drive that does
   not answer within ``boot_timeout`` is named in the error);
2. SDO configuration in pre-operational: mode of operation 0x6060 (profile velocity, or cyclic
   synchronous velocity), max profile velocity 0x607F from the wheel speed limit, profile
   acceleration/deceleration 0x6083/0x6084, quick-stop deceleration 0x6085, quick stop option
   0x605A (quick-stop ramp, then disabled), abort connection option 0x6007 (quick stop),
   producer heartbeat 0x1017, consumer heartbeat 0x1016 watching the host, and the PDOs:
   RxPDO1 = controlword 0x6040 + target velocity 0x60FF; TxPDO1 = statusword 0x6041 + position
   actual 0x6064; TxPDO2 = velocity actual 0x606C (statusword, velocity and position are 80 bits,
   more than one PDO holds); both TxPDOs sent on every SYNC (the EPOS4 has no event timer);
3. NMT start, then the CiA 402 enable sequence, shutdown → switch on → enable operation, checking
   the statusword after each step;
4. the host's own heartbeat starts, so a drive whose host dies stops its motor by itself.

Every cycle, ``set_wheel_speeds`` sends one RxPDO per drive and a SYNC; the drives answer with
their TxPDOs, which ``read()`` returns as wheel angles and speeds. Units: wheel rad and rad/s
here, motor rpm and encoder increments on the bus (:class:`drivers.kinematics.WheelGearing`).

Faults: EMCY messages are decoded and named; a drive in fault, an EMCY, a drive whose heartbeat
stops or a failing send quick-stops all three and is reported in ``read().faults``.
``fault_reset()`` tries a bounded number of times; after a bus error, ``recover()`` reopens the
bus with backoff and starts again. ``close()`` always leaves the drives quick-stopped and
disabled.
"""

from __future__ import annotations

import logging
import math
import struct
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import can
import canopen
import numpy as np
from numpy.typing import ArrayLike, NDArray

from drivers import cia402
from drivers.cia402 import State, state_of
from drivers.emcy import Emergency, decode_emergency
from drivers.kinematics import WheelGearing

log = logging.getLogger(__name__)

DEFAULT_DCF = Path(__file__).resolve().parent / "data" / "epos4_50_15_node1.dcf"


class DriveError(RuntimeError):
    """A drive that cannot be started or controlled; the message names the node."""


@dataclass(frozen=True)
class EposOptions:
    """Everything the driver needs besides the bus; every option has a default.

    Attributes:
        gearing: wheel ↔ motor conversions (gear ratio, encoder increments, per-wheel sign).
        max_wheel_speed: wheel speed limit [rad/s], written as 0x607F.
        acceleration: profile acceleration and deceleration of the wheels [rad/s²].
        quick_stop_deceleration: wheel deceleration on a quick stop [rad/s²].
        host_id: the host's node id for its heartbeat (0x700 + host_id).
        host_heartbeat_period: [s].
        drive_heartbeat_ms: the drives' heartbeat period (0x1017) [ms].
        consumer_timeout_ms: how long a drive waits for the host's heartbeat (0x1016) [ms].
        drive_timeout: how long the host waits for a drive's heartbeat [s].
        boot_timeout: wait for boot-up messages [s].
        state_timeout: wait for each CiA 402 transition [s].
        fault_reset_attempts: bounded retries of ``fault_reset``.
        cyclic_synchronous: use cyclic synchronous velocity (mode 9, RxPDO applied on SYNC)
            instead of profile velocity (mode 3).
        dcf: the object dictionary of the drives.
    """

    gearing: WheelGearing = field(default_factory=lambda: WheelGearing(12.0, 2000))
    max_wheel_speed: float = 40.0
    acceleration: float = 100.0
    quick_stop_deceleration: float = 200.0
    host_id: int = 0x64
    host_heartbeat_period: float = 0.05
    drive_heartbeat_ms: int = 50
    consumer_timeout_ms: int = 250
    drive_timeout: float = 0.25
    boot_timeout: float = 2.0
    state_timeout: float = 1.0
    sdo_timeout: float = 0.5
    fault_reset_attempts: int = 3
    cyclic_synchronous: bool = False
    dcf: Path = DEFAULT_DCF


@dataclass(frozen=True)
class DriveFault:
    """Why a drive (or the bus) stopped the wheels."""

    node_id: int | None
    kind: str  # "emcy", "fault", "heartbeat", "bus"
    message: str
    code: int = 0


@dataclass(frozen=True)
class WheelFeedback:
    """The drives' latest report, in wheel units and node order.

    Attributes:
        angles: wheel angles [rad] (cumulative, unwrapped from the 32-bit encoder counter).
        speeds: wheel angular speeds [rad/s].
        statuswords: the raw CiA 402 statuswords.
        states: the CiA 402 states they encode.
        faults: every fault seen since the last successful ``fault_reset`` (empty when healthy).
        stamp: ``time.monotonic()`` of the newest TxPDO [s].
    """

    angles: NDArray
    speeds: NDArray
    statuswords: tuple[int, ...]
    states: tuple[State, ...]
    faults: tuple[DriveFault, ...]
    stamp: float

    @property
    def enabled(self) -> bool:
        return all(state is State.OPERATION_ENABLED for state in self.states)


class _DriveState:
    """What the host knows of one drive (updated from the bus thread)."""

    def __init__(self) -> None:
        self.statusword = 0
        self.counts = 0  # cumulative, unwrapped
        self.raw_counts: int | None = None
        self.velocity_rpm = 0
        self.stamp = 0.0
        self.heartbeat = 0.0
        self.nmt_state: int | None = None
        self.booted = threading.Event()


class EposBank:
    """The three wheel drives of one robot, as one object."""

    def __init__(self, bus: can.BusABC, node_ids: Sequence[int] = (1, 2, 3), **options) -> None:
        self.options = EposOptions(**options)
        if len(node_ids) != 3:
            raise ValueError(f"an omni robot has three wheel drives, got node ids {list(node_ids)}")
        self.node_ids = tuple(node_ids)
        self._faults: list[DriveFault] = []
        self._lock = threading.Lock()
        self._rebuild(bus)
        self._heartbeat_task = None
        self._started = False
        self._stopped = False  # wheels held at zero after a fault, until fault_reset()

    # -- bus callbacks ------------------------------------------------------------------------
    def _subscribe(self) -> None:
        for node_id in self.node_ids:
            self.network.subscribe(cia402.HEARTBEAT_BASE + node_id, self._on_heartbeat)
            self.network.subscribe(cia402.EMCY_BASE + node_id, self._on_emcy)
            self.network.subscribe(cia402.TPDO_BASES[0] + node_id, self._on_tpdo1)
            self.network.subscribe(cia402.TPDO_BASES[1] + node_id, self._on_tpdo2)

    def _on_heartbeat(self, can_id: int, data: bytes, timestamp: float) -> None:
        drive = self._drives[can_id - cia402.HEARTBEAT_BASE]
        drive.heartbeat = time.monotonic()
        drive.nmt_state = data[0] & 0x7F if data else None
        if drive.nmt_state == cia402.NMT_STATE_BOOTUP:
            drive.booted.set()

    def _on_emcy(self, can_id: int, data: bytes, timestamp: float) -> None:
        emergency = decode_emergency(can_id - cia402.EMCY_BASE, bytes(data))
        if emergency.is_reset:
            log.info("%s", emergency)
            return
        log.warning("%s", emergency)
        self._record(DriveFault(emergency.node_id, "emcy", str(emergency), emergency.code))

    def _on_tpdo1(self, can_id: int, data: bytes, timestamp: float) -> None:
        if len(data) < 6:
            return
        statusword, counts = struct.unpack_from("<Hi", bytes(data))
        drive = self._drives[can_id - cia402.TPDO_BASES[0]]
        with self._lock:
            if drive.raw_counts is not None:
                step = (counts - drive.raw_counts + 2**31) % 2**32 - 2**31  # across the 32-bit wrap
                drive.counts += step
            else:
                drive.counts = counts
            drive.raw_counts = counts
            drive.statusword = statusword
            drive.stamp = time.monotonic()

    def _on_tpdo2(self, can_id: int, data: bytes, timestamp: float) -> None:
        if len(data) < 4:
            return
        (velocity,) = struct.unpack_from("<i", bytes(data))
        self._drives[can_id - cia402.TPDO_BASES[1]].velocity_rpm = velocity

    def _record(self, fault: DriveFault) -> None:
        with self._lock:
            if fault in self._faults:
                return
            self._faults.append(fault)
        self._stopped = True

    # -- start -------------------------------------------------------------------------------
    def start(self) -> None:
        """Reset, configure and enable the drives (see the module docstring); raises DriveError."""
        if self._started:
            return
        self.network.connect()
        self._subscribe()
        self._started = True
        for drive in self._drives.values():
            drive.booted.clear()
        self._send_nmt(cia402.NMT_RESET_COMMUNICATION)
        deadline = time.monotonic() + self.options.boot_timeout
        for node_id, drive in self._drives.items():
            if not drive.booted.wait(max(0.0, deadline - time.monotonic())):
                raise DriveError(
                    f"EPOS node {node_id} did not boot within {self.options.boot_timeout:g} s "
                    "(no boot-up message after NMT reset communication): check power, wiring, node id and bitrate"
                )
        for node_id in self.node_ids:
            self._configure(node_id)
        self._send_nmt(cia402.NMT_START)
        for node_id in self.node_ids:
            self._enable(node_id)
        self._heartbeat_task = self.network.send_periodic(
            cia402.HEARTBEAT_BASE + self.options.host_id,
            [cia402.NMT_STATE_OPERATIONAL],
            self.options.host_heartbeat_period,
        )
        now = time.monotonic()
        for drive in self._drives.values():
            drive.heartbeat = max(drive.heartbeat, now)
        self._wait_for_feedback()
        self._stopped = False
        log.info("EPOS nodes %s enabled", ", ".join(str(n) for n in self.node_ids))

    def _wait_for_feedback(self) -> None:
        """One SYNC, and the TxPDOs of every drive back, so that the first read() is current."""
        before = {node_id: drive.stamp for node_id, drive in self._drives.items()}
        deadline = time.monotonic() + self.options.state_timeout
        while time.monotonic() < deadline:
            self._send(cia402.SYNC_COB_ID, b"")
            time.sleep(0.005)
            if all(drive.stamp > before[node_id] for node_id, drive in self._drives.items()):
                return
        missing = [str(n) for n, drive in self._drives.items() if drive.stamp <= before[n]]
        raise DriveError(f"EPOS node {', '.join(missing)}: no TxPDO answered SYNC (PDO configuration not taken?)")

    def _send_nmt(self, command: int) -> None:
        self._send(cia402.NMT_COB_ID, bytes([command, 0]))

    def configuration(self) -> list[tuple[int, int, int]]:
        """(index, subindex, value) of every SDO write of the start sequence, in order.

        The same table drives :meth:`start` and the test that checks each object against the
        real EPOS4 dictionary (exists, writable, value fits the type).
        """
        o, gearing = self.options, self.options.gearing
        rpm_per_rad_s = gearing.gear_ratio * 60.0 / (2.0 * math.pi)
        mode = cia402.CYCLIC_SYNCHRONOUS_VELOCITY_MODE if o.cyclic_synchronous else cia402.PROFILE_VELOCITY_MODE
        rx_transmission = 1 if o.cyclic_synchronous else 255
        writes = [
            (cia402.MODES_OF_OPERATION, 0, mode),
            (cia402.MAX_PROFILE_VELOCITY, 0, math.ceil(o.max_wheel_speed * rpm_per_rad_s)),
            (cia402.PROFILE_ACCELERATION, 0, round(o.acceleration * rpm_per_rad_s)),
            (cia402.PROFILE_DECELERATION, 0, round(o.acceleration * rpm_per_rad_s)),
            (cia402.QUICK_STOP_DECELERATION, 0, round(o.quick_stop_deceleration * rpm_per_rad_s)),
            (cia402.QUICK_STOP_OPTION, 0, cia402.QUICK_STOP_WITH_QUICK_STOP_RAMP),
            (cia402.ABORT_CONNECTION_OPTION, 0, cia402.ABORT_CONNECTION_QUICK_STOP),
            (cia402.PRODUCER_HEARTBEAT, 0, o.drive_heartbeat_ms),
            (cia402.CONSUMER_HEARTBEAT, 1, (o.host_id << 16) | o.consumer_timeout_ms),
        ]
        return writes + self._pdo_writes(rx_transmission)

    def _pdo_writes(self, rx_transmission: int) -> list[tuple[int, int, int]]:
        """PDO configuration with COB-IDs in node-relative form (0 = this node's base id)."""

        def entry(index: int, bits: int) -> int:
            return (index << 16) | bits

        layout = [
            (cia402.RPDO_PARAMETERS, cia402.RPDO_MAPPING, cia402.RPDO_BASES, rx_transmission,
             [[entry(cia402.CONTROLWORD, 16), entry(cia402.TARGET_VELOCITY, 32)], [], [], []]),
            (cia402.TPDO_PARAMETERS, cia402.TPDO_MAPPING, cia402.TPDO_BASES, 1,
             [[entry(cia402.STATUSWORD, 16), entry(cia402.POSITION_ACTUAL, 32)],
              [entry(cia402.VELOCITY_ACTUAL, 32)], [], []]),
        ]  # fmt: skip
        writes = []
        for parameters, mapping, bases, transmission, maps in layout:
            for number, entries in enumerate(maps):
                writes.append((parameters + number, 1, cia402.PDO_DISABLED | bases[number]))
                if not entries:
                    continue
                writes.append((parameters + number, 2, transmission))
                writes.append((mapping + number, 0, 0))
                writes.extend((mapping + number, sub, value) for sub, value in enumerate(entries, start=1))
                writes.append((mapping + number, 0, len(entries)))
                writes.append((parameters + number, 1, bases[number]))
        return writes

    def _configure(self, node_id: int) -> None:
        node = self.nodes[node_id]
        for index, subindex, value in self.configuration():
            if index & 0xFE00 in (0x1400, 0x1800) and subindex == 1:
                value = value + node_id  # COB-IDs are node-relative in the table
            try:
                target = node.sdo[index] if subindex == 0 and not _is_record(node, index) else node.sdo[index][subindex]
                target.raw = value
            except (canopen.SdoCommunicationError, canopen.SdoAbortedError) as exc:
                raise DriveError(
                    f"EPOS node {node_id}: configuring 0x{index:04X}:{subindex:02X} failed: {exc}"
                ) from None

    def _statusword(self, node_id: int) -> int:
        try:
            return int(self.nodes[node_id].sdo[cia402.STATUSWORD].raw)
        except (canopen.SdoCommunicationError, canopen.SdoAbortedError) as exc:
            raise DriveError(f"EPOS node {node_id}: reading the statusword failed: {exc}") from None

    def _command(self, node_id: int, controlword: int, expect: State | None) -> None:
        try:
            self.nodes[node_id].sdo[cia402.CONTROLWORD].raw = controlword
        except (canopen.SdoCommunicationError, canopen.SdoAbortedError) as exc:
            raise DriveError(f"EPOS node {node_id}: writing controlword 0x{controlword:04X} failed: {exc}") from None
        if expect is None:
            return
        deadline = time.monotonic() + self.options.state_timeout
        while True:
            state = state_of(self._statusword(node_id))
            if state is expect:
                return
            if time.monotonic() > deadline:
                raise DriveError(
                    f"EPOS node {node_id}: controlword 0x{controlword:04X} should lead to {expect.name}, "
                    f"the drive stays in {state.name}"
                )
            time.sleep(0.005)

    def _enable(self, node_id: int) -> None:
        state = state_of(self._statusword(node_id))
        if state is State.FAULT:
            self._reset_node_fault(node_id)
        self._command(node_id, cia402.CW_SHUTDOWN, State.READY_TO_SWITCH_ON)
        self._command(node_id, cia402.CW_SWITCH_ON, State.SWITCHED_ON)
        self._command(node_id, cia402.CW_ENABLE_OPERATION, State.OPERATION_ENABLED)

    def _reset_node_fault(self, node_id: int) -> None:
        for attempt in range(1, self.options.fault_reset_attempts + 1):
            self._command(node_id, cia402.CW_DISABLE_VOLTAGE, None)
            self._command(node_id, cia402.CW_FAULT_RESET, None)  # rising edge of bit 7
            time.sleep(0.01 * attempt)
            if state_of(self._statusword(node_id)) is not State.FAULT:
                return
        raise DriveError(f"EPOS node {node_id}: still in fault after {self.options.fault_reset_attempts} fault resets")

    # -- cyclic ------------------------------------------------------------------------------
    def _send(self, can_id: int, data: bytes) -> bool:
        try:
            self.network.send_message(can_id, data)
            return True
        except (can.CanError, OSError) as exc:
            self._record(DriveFault(None, "bus", f"CAN send failed: {exc}"))
            return False

    def set_wheel_speeds(self, speeds: ArrayLike) -> None:
        """Command three wheel angular speeds [rad/s] (one RxPDO per drive, then SYNC).

        After a fault the drives are held quick-stopped whatever is asked, until
        :meth:`fault_reset`. Non-finite speeds command zero.
        """
        if not self._started:
            raise DriveError("EposBank.start() must succeed before commanding wheel speeds")
        self._check_heartbeats()
        wheels = np.nan_to_num(np.asarray(speeds, dtype=float).reshape(3), nan=0.0, posinf=0.0, neginf=0.0)
        wheels = np.clip(wheels, -self.options.max_wheel_speed, self.options.max_wheel_speed)
        rpm = np.round(self.options.gearing.motor_rpm(wheels)).astype(int)
        controlword = cia402.CW_QUICK_STOP if self._stopped else cia402.CW_ENABLE_OPERATION
        for node_id, value in zip(self.node_ids, rpm, strict=True):
            target = 0 if self._stopped else int(value)
            self._send(cia402.RPDO_BASES[0] + node_id, struct.pack("<Hi", controlword, target))
        self._send(cia402.SYNC_COB_ID, b"")

    def _check_heartbeats(self) -> None:
        now = time.monotonic()
        for node_id, drive in self._drives.items():
            if now - drive.heartbeat > self.options.drive_timeout:
                self._record(
                    DriveFault(
                        node_id, "heartbeat", f"EPOS node {node_id}: heartbeat lost for {now - drive.heartbeat:.2f} s"
                    )
                )

    def read(self) -> WheelFeedback:
        """The latest feedback (never blocks); drive faults found here stop all wheels."""
        if self._started:
            self._check_heartbeats()
        with self._lock:
            counts = np.array([self._drives[n].counts for n in self.node_ids], dtype=float)
            rpm = np.array([self._drives[n].velocity_rpm for n in self.node_ids], dtype=float)
            words = tuple(self._drives[n].statusword for n in self.node_ids)
            stamp = max(self._drives[n].stamp for n in self.node_ids)
        states = tuple(state_of(word) for word in words)
        for node_id, state in zip(self.node_ids, states, strict=True):
            if self._started and state in (State.FAULT, State.FAULT_REACTION_ACTIVE):
                self._record(DriveFault(node_id, "fault", f"EPOS node {node_id}: drive in {state.name}"))
        with self._lock:
            faults = tuple(self._faults)
        gearing = self.options.gearing
        return WheelFeedback(
            angles=gearing.wheel_angles(counts),
            speeds=gearing.wheel_speeds(rpm),
            statuswords=words,
            states=states,
            faults=faults,
            stamp=stamp,
        )

    def quick_stop(self) -> None:
        """Quick-stop all drives now (by RxPDO and, where the drive answers, by SDO)."""
        self._stopped = True
        for node_id in self.node_ids:
            self._send(cia402.RPDO_BASES[0] + node_id, struct.pack("<Hi", cia402.CW_QUICK_STOP, 0))
        self._send(cia402.SYNC_COB_ID, b"")

    def _alive(self, node_id: int) -> bool:
        """The drive's heartbeat was seen recently (SDO to a dead drive would only time out)."""
        return time.monotonic() - self._drives[node_id].heartbeat <= self.options.drive_timeout

    def _wait_for_standstill(self, timeout: float, threshold_rpm: float = 5.0) -> bool:
        """Keep SYNC going until every drive reports less than ``threshold_rpm`` (or time runs out)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self._send(cia402.SYNC_COB_ID, b"")
            time.sleep(0.01)
            if all(abs(drive.velocity_rpm) < threshold_rpm for drive in self._drives.values()):
                return True
        return False

    def fault_reset(self) -> bool:
        """Reset faulted drives and re-enable all; True when all three are enabled again."""
        try:
            for node_id in self.node_ids:
                state = state_of(self._statusword(node_id))
                if state in (State.FAULT, State.FAULT_REACTION_ACTIVE):
                    self._reset_node_fault(node_id)
            for node_id in self.node_ids:
                if state_of(self._statusword(node_id)) is not State.OPERATION_ENABLED:
                    self._enable(node_id)
        except DriveError as exc:
            log.warning("fault reset failed: %s", exc)
            return False
        with self._lock:
            self._faults.clear()
        now = time.monotonic()
        for drive in self._drives.values():
            drive.heartbeat = max(drive.heartbeat, now - self.options.drive_timeout / 2)
        self._stopped = False
        return True

    def recover(self, open_bus: Callable[[], can.BusABC], attempts: int = 5, first_delay: float = 0.1) -> bool:
        """After a bus error or bus-off: reopen the bus and start again, with backoff.

        ``open_bus`` makes a fresh bus (e.g. ``lambda: drivers.can_bus.open_bus("socketcan:can0")``);
        waits double from ``first_delay`` between attempts. The wheels stay stopped throughout;
        True when the drives are enabled again on the new bus.
        """
        self.close()
        delay = first_delay
        for attempt in range(1, attempts + 1):
            try:
                bus = open_bus()
            except Exception as exc:  # any failure to open counts as a failed attempt
                log.warning("reopening the CAN bus, attempt %d/%d: %s", attempt, attempts, exc)
            else:
                self._rebuild(bus)
                try:
                    self.start()
                    log.info("CAN bus reopened and drives enabled after %d attempt(s)", attempt)
                    return True
                except DriveError as exc:
                    log.warning("restarting the drives, attempt %d/%d: %s", attempt, attempts, exc)
                    self.close()
            time.sleep(delay)
            delay *= 2.0
        return False

    def _rebuild(self, bus: can.BusABC) -> None:
        """The same drives on a new bus: a fresh canopen network, state and fault list."""
        self.bus = bus
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = 0.1
        self.nodes = {
            node_id: self.network.add_node(node_id, canopen.import_od(str(self.options.dcf), node_id=node_id))
            for node_id in self.node_ids
        }
        for node in self.nodes.values():
            node.sdo.RESPONSE_TIMEOUT = self.options.sdo_timeout
        self._drives = {node_id: _DriveState() for node_id in self.node_ids}
        with self._lock:
            self._faults.clear()

    def close(self) -> None:
        """Quick-stop and disable all drives, stop the host heartbeat, stop listening.

        Safe to call at any point, more than once, and when the bus or a drive is gone; the bus
        itself belongs to the caller and stays open.
        """
        if self._started:
            self.quick_stop()
            alive = [node_id for node_id in self.node_ids if self._alive(node_id)]
            for node_id in alive:
                try:
                    self.nodes[node_id].sdo[cia402.CONTROLWORD].raw = cia402.CW_QUICK_STOP
                except Exception as exc:
                    log.info("EPOS node %d: quick stop by SDO failed (%s)", node_id, exc)
            self._wait_for_standstill(timeout=0.5)
            for node_id in alive:
                try:
                    self.nodes[node_id].sdo[cia402.CONTROLWORD].raw = cia402.CW_DISABLE_VOLTAGE
                    # A clean stop: the drive no longer watches the host, so ending the host's
                    # heartbeat below is not a heartbeat error (a host that dies still is one).
                    self.nodes[node_id].sdo[cia402.CONSUMER_HEARTBEAT][1].raw = 0
                except Exception as exc:
                    log.info("EPOS node %d: disable by SDO failed (%s)", node_id, exc)
        if self._heartbeat_task is not None:
            self._heartbeat_task.stop()
            self._heartbeat_task = None
        if self.network.notifier is not None:
            self.network.notifier.stop(1.0)
            self.network.notifier = None
        self._started = False

    def __enter__(self) -> EposBank:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _is_record(node, index: int) -> bool:
    return not isinstance(node.object_dictionary[index], canopen.objectdictionary.ODVariable)


__all__ = ["DEFAULT_DCF", "DriveError", "DriveFault", "Emergency", "EposBank", "EposOptions", "WheelFeedback"]
