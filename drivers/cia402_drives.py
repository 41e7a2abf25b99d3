"""The driver of CiA 402 wheel drives (one per wheel) in profile velocity mode, over CANopen
(``canopen`` on python-can), on the standard objects only; :class:`drivers.epos.EposBank` adds
what the maxon EPOS4 has besides.

The drives' own object dictionary (their EDS or DCF, which the robot file names) is checked
first against what the safety promises need (:mod:`drivers.cia402_requirements`): a drive without
those objects is refused before anything is sent.

The invariant it keeps: **a wheel turns only on a setpoint that a running control loop sent just
now** — not after a restart, not during a hang, not after a drive left OPERATION ENABLED.

Bring-up (``start()``, and ``fault_reset()`` after any fault), in the order CiA 301/402 want:

0. (``start()`` only) Every frame the bus received before is dropped: old boot-ups and someone
   else's SDO responses would otherwise be taken for the answers to this start's requests.
1. NMT reset communication to each drive, then its boot-up message (a drive that does not answer
   within ``boot_timeout`` is named). Reset communication restores the communication objects
   (PDOs, heartbeats) but not the application: a drive left turning by a crashed host keeps
   turning at its old 0x60FF. So, first of all, 0x60FF = 0 by SDO; a powered drive is
   quick-stopped, waited for at standstill and disabled.
2. The drive's own settings are read and checked against the configuration; a mismatch refuses
   the start in one line naming the object and both values (:func:`drivers.cia402_settings.
   settings_problem`: the velocity unit, encoder resolution, speed and acceleration limits where
   the drive has them, and the serial numbers 0x1018:04 when the robot file names them).
3. SDO configuration (:func:`drivers.cia402_settings.configuration`): profile velocity mode, limits and ramps,
   quick stop option 6 (ramp down and *hold* in QUICK STOP ACTIVE: the motors stay powered at
   zero speed and the robot cannot roll), abort connection option 3 (quick stop) and error
   behaviour 0x1029 = 0 (pre-operational, where the drive has 0x1029) on a communication error,
   the drives' heartbeat, their
   watch on the host's heartbeat (0x1016), and the PDOs (:mod:`drivers.epos_pdo`).
4. NMT start, a zero RxPDO, the CiA 402 enable sequence with 0x60FF = 0, then a zero setpoint,
   the first host heartbeat and the first TxPDOs of every drive.

Every cycle ``set_wheel_speeds`` sends one RxPDO per drive, a SYNC and, from the calling thread
itself, the host's heartbeat (at most every ``host_heartbeat_period``). There is no periodic
task: a loop that stops calling it (a deadlock, a blocked call, SIGSTOP) stops the heartbeat, and
each drive quick-stops by itself ``consumer_timeout_ms`` after the last one, that is at most that
long after the loop's last setpoint. ``read()`` returns the TxPDOs as wheel angles and speeds.
Units: wheel rad and rad/s here; on the bus, the drive's velocity unit (motor rpm or encoder
increments per second: ``velocity_unit``) and encoder increments
(:class:`drivers.kinematics.WheelGearing`, :class:`drivers.cia402_settings.DriveOptions`).

Faults stop all wheels (quick stop, held) and are named in ``read().faults``: an error
EMCY (warnings are only logged; the drive's error table, :attr:`Cia402Bank.ERRORS`), a malformed EMCY or heartbeat from
a drive, and, while commanding, a drive whose heartbeat is missing, that is not NMT operational
(its PDOs are dead, so it is quick-stopped by SDO), whose TxPDOs are older than
``feedback_timeout``, or that is not OPERATION ENABLED; a failing send; a bus-off, error-passive
or restarted CAN controller (error frames, on their own listener). ``fault_reset()`` runs the
whole bring-up again (bounded); ``recover()`` reopens the bus with backoff. ``close()`` quick-stops,
waits for standstill and then disables the drives.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import struct
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import can
import canopen
import numpy as np
from numpy.typing import ArrayLike

from drivers import cia301_errors, cia402
from drivers.bus_monitor import BusMonitor
from drivers.cia402 import State, state_of
from drivers.cia402_requirements import requirement_problem
from drivers.cia402_settings import DriveOptions, configuration, encoder_resolution, has_object, settings_problem
from drivers.emcy import EmcyHistory, Emergency
from drivers.epos_pdo import RX_PDO1, TX_PDO1, TX_PDO2
from drivers.faults import DriveFault
from drivers.identifiers import identifier_problems
from drivers.object_dictionary import load_dictionary
from drivers.velocity_check import FACTOR, WINDOW_S, VelocityAgreement
from drivers.wheel_drives import DriveError, DriveIdentity, DriveInspection, WheelFeedback

log = logging.getLogger(__name__)

STANDSTILL_RPM = 5.0


def _with_heartbeat(report: DriveInspection, beats: list[float], period: float) -> DriveInspection:
    """``report`` with the heartbeat's mean period from its arrival times ``beats`` [s]; a
    missing or a heartbeat slower than twice its ``period`` [s] is its problem (unless it has one)."""
    heartbeat = (beats[-1] - beats[0]) / (len(beats) - 1) if len(beats) >= 2 else None
    problem = report.problem
    if problem is None and heartbeat is None:
        problem = f"no heartbeat at 0x1017 = {period * 1000:.0f} ms"
    elif problem is None and heartbeat is not None and heartbeat > 2.0 * period:
        problem = f"heartbeat every {heartbeat * 1000:.0f} ms at 0x1017 = {period * 1000:.0f} ms"
    return dataclasses.replace(report, heartbeat_s=heartbeat, problem=problem)


def _without_node(exc: DriveError, device: str, node_id: int) -> str:
    return str(exc).removeprefix(f"{device} {node_id}: ")


class _DriveState:
    """What the host knows of one drive (updated from the bus thread)."""

    def __init__(self, agreement: VelocityAgreement) -> None:
        self.agreement = agreement  # its reported speed against its encoder
        self.statusword = 0
        self.counts = 0  # cumulative, unwrapped
        self.raw_counts: int | None = None
        self.counted_at = 0.0  # the timestamp of the frame that brought ``counts`` [s]
        self.velocity = 0  # 0x606C, in the drive's velocity unit
        self.stamp = 0.0  # newest TxPDO 1 (statusword, position)
        self.heartbeat = 0.0
        self.nmt_state: int | None = None
        self.booted = threading.Event()


class Cia402Bank:
    """The wheel drives of one robot (one per wheel, in wheel order), as one object.

    What a make of drive has besides the standard objects is a subclass: its options
    (:attr:`OPTIONS`), its name in messages (:attr:`DEVICE`), its error table (:attr:`ERRORS`),
    and the methods :meth:`_configuration`, :meth:`_settings_problem`, :meth:`_resolution` and
    :meth:`_supply_volts`.
    """

    OPTIONS: type[DriveOptions] = DriveOptions
    DEVICE = "CiA 402 node"
    ERRORS = staticmethod(cia301_errors.lookup)

    def __init__(self, bus: can.BusABC, node_ids: Sequence[int] = (1, 2, 3), **options) -> None:
        self.options = self.OPTIONS(**options)
        if self.options.dcf is None:
            raise ValueError("the drives' own object dictionary (EDS or DCF) is needed: [drives] dictionary")
        self.dcf = Path(self.options.dcf)
        if len(node_ids) != self.options.gearing.count:
            raise ValueError(f"one drive per wheel: {self.options.gearing.count} wheels, got node ids {list(node_ids)}")
        problems = identifier_problems(node_ids, self.options.host_id)
        if problems:
            raise ValueError(f"CAN identifiers: {problems[0]}")
        if self.options.serial_numbers is not None and len(self.options.serial_numbers) != len(node_ids):
            raise ValueError(f"one serial number per drive, got {list(self.options.serial_numbers)}")
        self.node_ids = tuple(node_ids)
        # The drives' velocity units per motor rpm, in wheel order (1.0 for drives in rpm).
        self._units_per_rpm = np.array([self.options.units_per_rpm(i) for i in range(len(self.node_ids))])
        self._per_rpm = dict(zip(self.node_ids, self._units_per_rpm.tolist(), strict=True))
        # Encoder increments per second per velocity unit, for the speed/encoder check.
        counts = self.options.gearing.encoder_counts
        self._increments_per_unit = {
            node_id: counts[i] / 60.0 / self._per_rpm[node_id] for i, node_id in enumerate(self.node_ids)
        }
        self._faults: list[DriveFault] = []
        self._warnings: list[str] = []
        self._lock = threading.Lock()
        # One SDO transfer at a time: canopen's SDO client has no lock of its own, and the supply
        # voltage is read from another thread than the loop's (robot_agent.runtime.supply_monitor).
        self._sdo_lock = threading.Lock()
        self._started = False
        self._commanding = False  # bring-up done: the per-cycle checks apply
        self._stopped = True  # wheels held quick-stopped after a fault, until the next bring-up
        self._sdo_stopped: set[int] = set()
        self._last_heartbeat = 0.0
        self._rebuild(bus)
        # The dictionary the nodes were just given, checked before anything is sent.
        problem = requirement_problem(self.nodes[self.node_ids[0]].object_dictionary)
        if problem is not None:
            raise DriveError(f"drive dictionary {self.dcf.name}: {problem}; refusing the drives")

    # -- bus callbacks ------------------------------------------------------------------------
    def _on_heartbeat(self, node_id: int, state: int) -> None:
        drive = self._drives[node_id]
        drive.heartbeat = time.monotonic()
        drive.nmt_state = state
        if state == cia402.NMT_STATE_BOOTUP:
            drive.booted.set()

    def _on_emcy(self, node_id: int, entry) -> None:
        emergency = Emergency(node_id, entry.code, entry.register, bytes(entry.data), self.ERRORS, self.DEVICE)
        since = self._emcy.record(emergency, self.nodes[node_id].emcy, time.monotonic())
        more = f" ({since} more since the last report)" if since else ""
        if emergency.is_reset:
            if since is not None:
                log.info("%s%s", emergency, more)
        elif emergency.is_warning:
            if since is not None:
                log.warning("%s: a warning, the wheels keep turning%s", emergency, more)
            with self._lock:
                if str(emergency) not in self._warnings:
                    self._warnings = [*self._warnings[-9:], str(emergency)]
        else:
            if since is not None:
                log.warning("%s%s", emergency, more)
            self._record(DriveFault(node_id, "emcy", str(emergency), emergency.code))

    def emcy_count(self, node_id: int) -> int:
        """How many EMCYs ``node_id`` sent since this bus was opened (its history is bounded)."""
        return self._emcy.counts[node_id]

    def _on_foreign_host_heartbeat(self, _can_id: int, _data: bytearray, _timestamp: float) -> None:
        """A frame on the host's heartbeat COB-ID that this host did not send (python-can does not
        deliver a bus's own frames to it): a second host, or a device at the host's node id."""
        self._foreign_host_at = time.monotonic()
        if self._commanding and not self._stopped:
            self._record(DriveFault(None, "identifier", self._foreign_host_text()))

    def _foreign_host_text(self) -> str:
        cob_id = cia402.HEARTBEAT_BASE + self.options.host_id
        return (
            f"CAN: someone else on the bus sends the host's heartbeat 0x{cob_id:03X} (a second host, or a "
            f"device at node id {self.options.host_id}): it would keep the drives enabled after this host died"
        )

    def _on_tpdo1(self, node_id: int, can_id: int, data: bytes, timestamp: float) -> None:
        if len(data) != TX_PDO1.size:
            return  # a stale stamp then shows it
        statusword, counts = struct.unpack(TX_PDO1.format, bytes(data))
        drive = self._drives[node_id]
        with self._lock:
            if drive.raw_counts is not None:
                step = (counts - drive.raw_counts + 2**31) % 2**32 - 2**31  # across the 32-bit wrap
                drive.counts += step
            else:
                drive.counts = counts
            drive.raw_counts = counts
            drive.counted_at = timestamp  # when the drive sent it (the frame's timestamp)
            drive.statusword = statusword
            drive.stamp = time.monotonic()

    def _on_tpdo2(self, node_id: int, can_id: int, data: bytes, timestamp: float) -> None:
        if len(data) != TX_PDO2.size:
            return
        drive = self._drives[node_id]
        (drive.velocity,) = struct.unpack(TX_PDO2.format, bytes(data))
        if not self._commanding or self._stopped:
            drive.agreement.reset()
            return
        increments_per_s = drive.velocity * self._increments_per_unit[node_id]
        # Timed by the position frame's own timestamp (drivers.velocity_check says why).
        with self._lock:
            counts, counted_at = drive.counts, drive.counted_at
        ratio = drive.agreement.sample(counted_at, counts, increments_per_s)
        if ratio is not None:
            self._record(DriveFault(node_id, "velocity", self._disagreement_text(node_id, ratio)))

    def _disagreement_text(self, node_id: int, ratio: float) -> str:
        unit = self.options.velocity_unit
        return (
            f"{self.DEVICE} {node_id}: its speed 0x606C says {ratio:.3g} × what its encoder 0x6064 turned in "
            f"{WINDOW_S:g} s of steady motion (more than {FACTOR:g}× apart): is velocity_unit = {unit!r} the "
            "drive's unit?"
        )

    def _record(self, fault: DriveFault) -> None:
        """A fault: recorded once, and all wheels quick-stopped at once."""
        with self._lock:
            if fault in self._faults:
                return
            self._faults.append(fault)
        if not self._stopped:
            log.error("%s: quick-stopping all drives", fault.message)
        self._stopped = True
        self._send_quick_stop()

    # -- bring-up -----------------------------------------------------------------------------
    def start(self) -> None:
        """Reset, check, configure and enable the drives (see the module docstring); raises DriveError."""
        if self._started:
            return
        stale = self._discard_pending()
        if stale:
            log.info("CAN: dropped %d frames received before start", stale)
        self.network.connect()
        notifier = self.network.notifier
        if notifier is None:  # canopen makes one in connect(); without it no frame would arrive
            raise DriveError("CAN: the network has no notifier after connect()")
        notifier.add_listener(self._monitor)
        for node_id in self.node_ids:
            self.network.subscribe(cia402.TPDO_BASES[0] + node_id, functools.partial(self._on_tpdo1, node_id))
            self.network.subscribe(cia402.TPDO_BASES[1] + node_id, functools.partial(self._on_tpdo2, node_id))
        self.network.subscribe(cia402.HEARTBEAT_BASE + self.options.host_id, self._on_foreign_host_heartbeat)
        self._listening_since = time.monotonic()
        self._started = True
        self._bring_up()
        log.info("%ss %s enabled", self.DEVICE, ", ".join(str(n) for n in self.node_ids))

    def _discard_pending(self, limit_s: float = 0.5) -> int:
        """Drop what the bus received before start() (at most ``limit_s`` of reading): the bus may
        have been open for seconds, and old boot-ups or someone else's SDO responses must not be
        taken for the answers to this start's own NMT reset and SDO requests. Returns the count."""
        dropped = 0
        deadline = time.monotonic() + limit_s
        try:
            while time.monotonic() < deadline and self.bus.recv(timeout=0) is not None:
                dropped += 1
        except (can.CanError, OSError) as exc:
            raise DriveError(f"CAN: reading the bus failed before start: {exc}") from None
        return dropped

    def _reset_communication(self) -> list[int]:
        """NMT reset communication to every drive; the node ids whose boot-up message did not
        come within ``boot_timeout``."""
        for node_id, drive in self._drives.items():
            drive.booted.clear()
            self._send_nmt(cia402.NMT_RESET_COMMUNICATION, node_id)
        deadline = time.monotonic() + self.options.boot_timeout
        return [
            node_id
            for node_id, drive in self._drives.items()
            if not drive.booted.wait(max(0.0, deadline - time.monotonic()))
        ]

    def _no_boot_up(self) -> str:
        return (
            f"did not boot within {self.options.boot_timeout:g} s (no boot-up message after NMT reset "
            "communication): check power, wiring, node id and bitrate"
        )

    def _bring_up(self) -> None:
        self._commanding, self._stopped = False, True
        silent = self._reset_communication()
        if silent:
            raise DriveError(f"{self.DEVICE} {silent[0]} {self._no_boot_up()}")
        began = time.monotonic()
        for node_id in self.node_ids:
            self._make_safe(node_id)
        self._refuse_a_second_host(began)
        writes = [self._configuration(position) for position in range(len(self.node_ids))]
        for position, node_id in enumerate(self.node_ids):
            if self.options.check_settings:
                self._check_settings(position, node_id, writes[position])
        for position, node_id in enumerate(self.node_ids):
            self._configure(node_id, writes[position])
        for node_id in self.node_ids:
            self._send_nmt(cia402.NMT_START, node_id)
        # A zero RxPDO before the enable sequence: the first RxPDO a drive sees is zero speed.
        frame = struct.pack(RX_PDO1.format, cia402.CW_SHUTDOWN, 0)
        for node_id in self.node_ids:
            self._send(cia402.RPDO_BASES[0] + node_id, frame)
        for node_id in self.node_ids:
            self._enable(node_id)
        with self._lock:
            self._faults.clear()
            self._warnings.clear()
        self._sdo_stopped.clear()
        self._stopped = False
        self._send_setpoints(np.zeros(len(self.node_ids), dtype=int))
        self._wait_for_feedback()
        self._commanding = True

    def _refuse_a_second_host(self, began: float) -> None:
        """Listen for at least ``host_listen_window`` for anyone else sending the host's heartbeat
        (the drives are zeroed and stopped already); raises DriveError if someone does."""
        window = self.options.host_listen_window
        rest = min(self._listening_since + window - time.monotonic(), window)  # start() set the first
        if rest > 0:
            time.sleep(rest)
        if self._foreign_host_at >= began - window:
            raise DriveError(f"{self._foreign_host_text()}; refusing to start")

    def _sdo_quick_stop(self, node_id: int) -> State:
        """By SDO (which works in every NMT state but stopped): 0x60FF = 0, and a quick stop if the
        drive is enabled; returns the state it was in."""
        self._sdo_write(node_id, cia402.TARGET_VELOCITY, 0, 0, "zeroing the target velocity")
        state = state_of(self._statusword(node_id))
        if state is State.OPERATION_ENABLED:
            self._sdo_write(node_id, cia402.CONTROLWORD, 0, cia402.CW_QUICK_STOP, "quick stop")
        return state

    def _make_safe(self, node_id: int) -> None:
        """Zero setpoint first; a drive still powered (left by a host that died) stopped and disabled."""
        state = self._sdo_quick_stop(node_id)
        if state not in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE):
            return
        log.warning("%s %d was still %s at start: stopping it", self.DEVICE, node_id, state.name)
        deadline = time.monotonic() + self.options.state_timeout
        speed = abs(self._sdo_rpm(node_id))
        while speed >= STANDSTILL_RPM and time.monotonic() < deadline:
            time.sleep(0.01)
            speed = abs(self._sdo_rpm(node_id))
        if speed >= STANDSTILL_RPM:
            raise DriveError(f"{self.DEVICE} {node_id}: still turning at {speed:.0f} rpm after a quick stop at start")
        if state_of(self._statusword(node_id)) is not State.FAULT:
            self._sdo_write(node_id, cia402.CONTROLWORD, 0, cia402.CW_DISABLE_VOLTAGE, "disable voltage")

    def _sdo_rpm(self, node_id: int) -> float:
        """The drive's 0x606C by SDO [motor rpm]."""
        return self._sdo_read(node_id, cia402.VELOCITY_ACTUAL, 0) / self._per_rpm[node_id]

    # -- what a make of drive has of its own (overridden by EposBank) ---------------------------
    def _dictionary(self) -> canopen.ObjectDictionary:
        return self.nodes[self.node_ids[0]].object_dictionary

    def _configuration(self, position: int) -> list[tuple[int, int, int]]:
        """The bring-up's SDO writes for the drive at ``position`` (module docstring, step 3)."""
        return configuration(self.options, position, self._dictionary())

    def _settings_problem(self, position: int, node_id: int, writes: list[tuple[int, int, int]]) -> str | None:
        """The drive's own settings against the configuration (module docstring, step 2)."""
        read = functools.partial(self._sdo_read, node_id)
        return settings_problem(self.options, read, position, writes, self._dictionary())

    def _resolution(self, node_id: int) -> tuple[int | None, str, str]:
        """The drive's encoder increments per motor turn (None: it does not say), the object it
        keeps them in, and its name."""
        if not has_object(self._dictionary(), cia402.POSITION_ENCODER_RESOLUTION, 2):
            return None, "none", "encoder resolution"
        return encoder_resolution(functools.partial(self._sdo_read, node_id)), "0x608F", "position encoder resolution"

    def _supply_volts(self, node_id: int) -> float | None:
        """The drive's supply voltage [V] by SDO, None when it has no object for it: 0x6079 DC
        link circuit voltage [mV] (CiA 402)."""
        if not has_object(self._dictionary(), cia402.DC_LINK_VOLTAGE):
            return None
        return self._sdo_read(node_id, cia402.DC_LINK_VOLTAGE, 0) / 1000.0

    def _check_settings(self, position: int, node_id: int, configuration: list[tuple[int, int, int]]) -> None:
        problem = self._settings_problem(position, node_id, configuration)
        if problem is not None:
            raise DriveError(f"{self.DEVICE} {node_id}: {problem}; refusing to start")

    def _configure(self, node_id: int, configuration: list[tuple[int, int, int]]) -> None:
        for index, subindex, value in configuration:
            if index & 0xFE00 in (cia402.RPDO_PARAMETERS, cia402.TPDO_PARAMETERS) and subindex == 1:
                value = value + node_id  # COB-IDs are node-relative in the table
            self._sdo_write(node_id, index, subindex, value, "configuring")

    def _enable(self, node_id: int) -> None:
        state = state_of(self._statusword(node_id))
        if state in (State.FAULT, State.FAULT_REACTION_ACTIVE):
            self._reset_node_fault(node_id)
        elif state is State.QUICK_STOP_ACTIVE:
            self._command(node_id, cia402.CW_DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED)
        # 0x60FF is 0 already (_make_safe, then the zero RxPDO): enabling turns nothing.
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
        code = self._error_code(node_id)
        raise DriveError(
            f"{self.DEVICE} {node_id}: still in fault ({code}) after {self.options.fault_reset_attempts} fault resets"
        )

    def _wait_for_feedback(self) -> None:
        """SYNC and heartbeat until every drive is NMT operational and its TxPDOs came back."""
        before = {node_id: drive.stamp for node_id, drive in self._drives.items()}
        deadline = time.monotonic() + self.options.boot_timeout
        while time.monotonic() < deadline:
            self._send_host_heartbeat(force=True)
            self._send(cia402.SYNC_COB_ID, b"")
            time.sleep(0.005)
            if all(
                drive.stamp > before[node_id] and drive.nmt_state == cia402.NMT_STATE_OPERATIONAL
                for node_id, drive in self._drives.items()
            ):
                return
        missing = [str(n) for n, d in self._drives.items() if d.stamp <= before[n]]
        if missing:
            nodes = ", ".join(missing)
            raise DriveError(f"{self.DEVICE} {nodes}: no TxPDO answered SYNC (PDO configuration not taken?)")
        late = [str(n) for n, d in self._drives.items() if d.nmt_state != cia402.NMT_STATE_OPERATIONAL]
        nodes = ", ".join(late)
        raise DriveError(f"{self.DEVICE} {nodes}: not NMT operational after NMT start (its heartbeat says so)")

    # -- preflight ------------------------------------------------------------------------------
    def inspect(self, heartbeats: int = 4) -> list[DriveInspection]:
        """A preflight look at every drive, in node order, that enables none and moves nothing
        (``omni-doctor``); a drive found powered with no master on the bus is stopped and disabled.

        NMT reset communication and each drive's boot-up; its identity (0x1018) and CiA 402
        state; its own settings as :meth:`start` checks them (module docstring, step 2), the
        serial numbers included; its heartbeat at the configured 0x1017, timed over
        ``heartbeats`` periods. Then NMT reset communication again, which leaves every drive
        pre-operational with the communication objects it has at power-on. Only for a bus that
        no other master drives (:func:`drivers.preflight.master_traffic`): a running agent's
        drives would lose their PDOs and quick-stop.
        """
        if self._started:
            raise DriveError("inspect() is for drives that this bank has not started")
        self._discard_pending()
        self.network.connect()
        period = self.options.drive_heartbeat_ms / 1000.0
        beats: dict[int, list[float]] = {node_id: [] for node_id in self.node_ids}

        def on_heartbeat(node_id: int, _can_id: int, data: bytes, _timestamp: float) -> None:
            if bytes(data[:1]) == bytes([cia402.NMT_STATE_PRE_OPERATIONAL]):
                beats[node_id].append(time.monotonic())

        listeners = {node_id: functools.partial(on_heartbeat, node_id) for node_id in self.node_ids}
        for node_id, listener in listeners.items():
            self.network.subscribe(cia402.HEARTBEAT_BASE + node_id, listener)
        found: dict[int, DriveInspection] = {}
        try:
            silent = self._reset_communication()
            for position, node_id in enumerate(self.node_ids):
                if node_id in silent:
                    found[node_id] = DriveInspection(node_id, booted=False, problem=self._no_boot_up())
                    continue
                try:
                    found[node_id] = self._inspect_one(position, node_id, self._configuration(position))
                    beats[node_id].clear()
                    self._sdo_write(
                        node_id, cia402.PRODUCER_HEARTBEAT, 0, self.options.drive_heartbeat_ms, "producer heartbeat"
                    )
                except DriveError as exc:
                    found[node_id] = DriveInspection(
                        node_id, booted=True, problem=_without_node(exc, self.DEVICE, node_id)
                    )
            time.sleep((heartbeats + 1.5) * period)
            for node_id, report in found.items():
                if report.identity is not None:
                    found[node_id] = _with_heartbeat(report, beats[node_id], period)
                found[node_id] = dataclasses.replace(
                    found[node_id], heartbeat_setting_ms=self.options.drive_heartbeat_ms
                )
        finally:
            for node_id, listener in listeners.items():
                self.network.unsubscribe(cia402.HEARTBEAT_BASE + node_id, listener)
            self._reset_communication()  # 0x1017 and every other communication object as at power-on
            if self.network.notifier is not None:
                self.network.notifier.stop(1.0)
                self.network.notifier = None
        return [found[node_id] for node_id in self.node_ids]

    # -- commissioning --------------------------------------------------------------------------
    def identities(self) -> list[DriveIdentity]:
        """Who each started drive is (0x1018) and its encoder's resolution (:meth:`_resolution`),
        in wheel order; DriveError when one does not answer."""
        found = []
        for node_id in self.node_ids:
            vendor, product, _, serial = self._identity(node_id)
            resolution, where, name = self._resolution(node_id)
            found.append(DriveIdentity(node_id, vendor, product, serial, resolution, where, name))
        return found

    def _identity(self, node_id: int) -> tuple[int, int, int, int]:
        """0x1018:01-04 (vendor, product, revision, serial); 0 for a subindex the drive lacks
        (CiA 301 makes only the vendor-ID mandatory)."""
        dictionary = self._dictionary()
        return tuple(  # type: ignore[return-value]
            self._sdo_read(node_id, cia402.IDENTITY, sub) if has_object(dictionary, cia402.IDENTITY, sub) else 0
            for sub in (1, 2, 3, 4)
        )

    def _error_code(self, node_id: int) -> str:
        """The drive's error code 0x603F, as text ("0x603F = 0x2310"), for a fault's message."""
        if not has_object(self._dictionary(), cia402.ERROR_CODE):
            return "the drive has no 0x603F to name it"
        return f"0x603F = 0x{self._sdo_read(node_id, cia402.ERROR_CODE, 0):04X}"

    def supply_voltage(self) -> float | None:
        """The drives' supply voltage [V]: the lowest :meth:`_supply_volts` of the drives whose
        heartbeat is alive, each by SDO; None when none answers with a plausible value. Blocks for
        up to one SDO timeout per drive: for a thread beside the loop
        (:mod:`robot_agent.runtime.supply_monitor`), never the loop itself."""
        readings = []
        for node_id in self.node_ids:
            if not self._alive(node_id):
                continue
            try:
                volts = self._supply_volts(node_id)
            except DriveError as exc:
                log.debug("%s", exc)
                continue
            if volts is not None:
                readings.append(volts)
        return min(readings) if readings else None

    def wheel_position(self, wheel: int) -> int:
        """Wheel ``wheel``'s (0-based) motor position now [increments], by SDO (0x6064)."""
        return self._sdo_read(self.node_ids[wheel], cia402.POSITION_ACTUAL, 0)

    def _inspect_one(self, position: int, node_id: int, writes: list[tuple[int, int, int]]) -> DriveInspection:
        vendor, product, revision, serial = self._identity(node_id)
        state = state_of(self._statusword(node_id))
        if state in (State.OPERATION_ENABLED, State.FAULT_REACTION_ACTIVE):
            # Powered with no master on the bus (nothing watches it: 0x1016 off): its wheel may
            # turn at an old 0x60FF. Stopped and disabled as start() does, before anything else.
            self._make_safe(node_id)
            stopped = f"was {state.name} with no master on the bus (quick-stopped and disabled now; is 0x1016 off?)"
            return DriveInspection(node_id, True, (vendor, product, revision, serial), state, problem=stopped)
        problem = self._settings_problem(position, node_id, writes)
        if problem is None and state is State.FAULT:
            problem = f"in FAULT, {self._error_code(node_id)}"
        return DriveInspection(
            node_id, True, identity=(vendor, product, revision, serial), state=state, problem=problem
        )

    # -- SDO helpers ----------------------------------------------------------------------------
    def _variable(self, node_id: int, index: int, subindex: int):
        node = self.nodes[node_id]
        entry = node.object_dictionary[index]
        return node.sdo[index] if isinstance(entry, canopen.objectdictionary.ODVariable) else node.sdo[index][subindex]

    def _sdo_write(self, node_id: int, index: int, subindex: int, value: int, what: str) -> None:
        try:
            with self._sdo_lock:
                self._variable(node_id, index, subindex).raw = value
        except (canopen.SdoCommunicationError, canopen.SdoAbortedError, can.CanError, OSError) as exc:
            raise DriveError(
                f"{self.DEVICE} {node_id}: {what}, 0x{index:04X}:{subindex:02X} = {value} failed: {exc}"
            ) from None

    def _sdo_read(self, node_id: int, index: int, subindex: int) -> int:
        try:
            with self._sdo_lock:
                return int(self._variable(node_id, index, subindex).raw)
        except (canopen.SdoCommunicationError, canopen.SdoAbortedError, can.CanError, OSError) as exc:
            raise DriveError(f"{self.DEVICE} {node_id}: reading 0x{index:04X}:{subindex:02X} failed: {exc}") from None

    def _statusword(self, node_id: int) -> int:
        return self._sdo_read(node_id, cia402.STATUSWORD, 0)

    def _command(self, node_id: int, controlword: int, expect: State | None) -> None:
        self._sdo_write(node_id, cia402.CONTROLWORD, 0, controlword, "controlword")
        if expect is None:
            return
        deadline = time.monotonic() + self.options.state_timeout
        while True:
            state = state_of(self._statusword(node_id))
            if state is expect:
                return
            if time.monotonic() > deadline:
                raise DriveError(
                    f"{self.DEVICE} {node_id}: controlword 0x{controlword:04X} should lead to {expect.name}, "
                    f"the drive stays in {state.name}"
                )
            time.sleep(0.005)

    # -- cyclic ------------------------------------------------------------------------------
    def _send(self, can_id: int, data: bytes) -> bool:
        try:
            self.network.send_message(can_id, data)
            return True
        except (can.CanError, OSError) as exc:
            self._record(DriveFault(None, "bus", f"CAN send failed: {exc}"))
            return False

    def _send_nmt(self, command: int, node_id: int) -> None:
        self._send(cia402.NMT_COB_ID, bytes([command, node_id]))

    def _send_host_heartbeat(self, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self._last_heartbeat >= self.options.host_heartbeat_period:
            self._last_heartbeat = now
            self._send(cia402.HEARTBEAT_BASE + self.options.host_id, bytes([cia402.NMT_STATE_OPERATIONAL]))

    def _send_setpoints(self, targets) -> None:
        """One RxPDO per drive: the controlword and 0x60FF ``targets`` [the drive's velocity unit]."""
        controlword = cia402.CW_QUICK_STOP if self._stopped else cia402.CW_ENABLE_OPERATION
        for node_id, value in zip(self.node_ids, targets, strict=True):
            target = 0 if self._stopped else int(value)
            self._send(cia402.RPDO_BASES[0] + node_id, struct.pack(RX_PDO1.format, controlword, target))

    def _send_quick_stop(self) -> None:
        """Quick stop by RxPDO to every drive, and a SYNC (never records a fault: a failing bus is
        already one)."""
        frame = struct.pack(RX_PDO1.format, cia402.CW_QUICK_STOP, 0)
        try:
            for node_id in self.node_ids:
                self.network.send_message(cia402.RPDO_BASES[0] + node_id, frame)
            self.network.send_message(cia402.SYNC_COB_ID, b"")
        except (can.CanError, OSError) as exc:
            log.info("quick stop by RxPDO failed: %s", exc)

    def set_wheel_speeds(self, speeds: ArrayLike, sync: bool = True) -> None:
        """Command the wheel angular speeds [rad/s]: one RxPDO per drive, a SYNC, and the host
        heartbeat (which proves to the drives that this loop runs).

        ``sync=False`` leaves the SYNC to a later :meth:`sync` in the same cycle: the RxPDOs act
        on arrival (transmission type 255), the SYNC only has the drives sample and send their
        TxPDOs, so a loop that sends it after its other work has those answers (and the host's
        handling of them) arrive while it sleeps, not while it works.

        After a fault the drives are held quick-stopped whatever is asked, until the next
        successful :meth:`fault_reset`; a drive that is not NMT operational is then stopped by
        SDO, since its RxPDOs no longer reach it. Non-finite speeds command zero.
        """
        if not self._started:
            raise DriveError(f"{type(self).__name__}.start() must succeed before commanding wheel speeds")
        self._check_drives()
        limit = self.options.max_wheel_speed
        flat = speeds.ravel() if isinstance(speeds, np.ndarray) else np.ravel(speeds)
        values = [float(v) for v in flat.tolist()]
        if len(values) != len(self.node_ids):
            raise ValueError(f"expected {len(self.node_ids)} wheel speeds, got {len(values)}")
        if all(math.isfinite(v) for v in values):
            wheels = [min(max(v, -limit), limit) for v in values]
        else:  # garbage from the controller: no wheel may act on any part of it
            self._record(DriveFault(None, "setpoint", f"non-finite wheel speed in {values} rad/s: all wheels stopped"))
            wheels = [0.0] * len(values)
        # In floats (three numpy operations on three numbers cost more than the rest of this
        # method in a slow phase: bench/cold_steps.py).
        rpm = self.options.gearing.motor_rpm_of(wheels)
        self._send_setpoints(
            [round(value * self._per_rpm[node_id]) for value, node_id in zip(rpm, self.node_ids, strict=True)]
        )
        if sync:
            self.sync()
        self._send_host_heartbeat()
        if self._stopped:
            self._stop_unreachable_drives()

    def sync(self) -> None:
        """A SYNC: every drive samples and sends its TxPDOs (feedback for the next :meth:`read`)."""
        self._send(cia402.SYNC_COB_ID, b"")

    def _stop_unreachable_drives(self) -> None:
        for node_id, drive in self._drives.items():
            reachable = drive.nmt_state == cia402.NMT_STATE_OPERATIONAL
            if reachable or node_id in self._sdo_stopped or not self._alive(node_id):
                continue
            self._sdo_stopped.add(node_id)
            try:
                self._sdo_quick_stop(node_id)
                log.warning("%s %d: not NMT operational, quick-stopped by SDO", self.DEVICE, node_id)
            except DriveError as exc:
                log.error("%s", exc)

    def _check_drives(self) -> None:
        """While commanding: every drive alive, NMT operational, fresh TxPDOs, OPERATION ENABLED."""
        if not self._commanding or self._stopped:
            return
        now = time.monotonic()
        for node_id, drive in self._drives.items():
            name = f"{self.DEVICE} {node_id}"
            if now - drive.heartbeat > self.options.drive_timeout:
                self._record(
                    DriveFault(node_id, "heartbeat", f"{name}: heartbeat lost for {now - drive.heartbeat:.2f} s")
                )
            elif drive.nmt_state != cia402.NMT_STATE_OPERATIONAL:
                nmt = drive.nmt_state
                described = "never heard" if nmt is None else NMT_NAMES.get(nmt, f"state 0x{nmt:02X}")
                self._record(DriveFault(node_id, "nmt", f"{name}: NMT {described}, its PDOs are dead"))
            if now - drive.stamp > self.options.feedback_timeout:
                self._record(DriveFault(node_id, "feedback", f"{name}: no TxPDO for {now - drive.stamp:.2f} s"))
                continue
            power = state_of(drive.statusword)
            if power in (State.FAULT, State.FAULT_REACTION_ACTIVE):
                self._record(DriveFault(node_id, "fault", f"{name}: drive in {power.name}"))
            elif power is not State.OPERATION_ENABLED:
                self._record(DriveFault(node_id, "state", f"{name}: left OPERATION_ENABLED, now {power.name}"))

    def motor_positions(self) -> list[float]:
        """Each motor's position [increments], cumulative, from the drives' newest TxPDOs (node
        order). Checks nothing and sends nothing: for a simulated robot body moved by real drives
        (``omni-agent --hil``), not for control."""
        with self._lock:
            return [float(self._drives[n].counts) for n in self.node_ids]

    def read(self) -> WheelFeedback:
        """The latest feedback (never blocks); a drive found unfit here stops all wheels."""
        if self._started:
            self._check_drives()
        with self._lock:
            counts = np.array([self._drives[n].counts for n in self.node_ids], dtype=float)
            rpm = np.array([self._drives[n].velocity for n in self.node_ids], dtype=float) / self._units_per_rpm
            words = tuple(self._drives[n].statusword for n in self.node_ids)
            stamp = min(self._drives[n].stamp for n in self.node_ids)
            faults, warnings = tuple(self._faults), tuple(self._warnings)
        gearing = self.options.gearing
        return WheelFeedback(
            angles=gearing.wheel_angles(counts),
            speeds=gearing.wheel_speeds(rpm),
            statuswords=words,
            states=tuple(state_of(word) for word in words),
            faults=faults,
            warnings=warnings,
            stamp=stamp,
        )

    def quick_stop(self) -> None:
        """Quick-stop all drives now; they hold at zero speed (QUICK STOP ACTIVE) until
        :meth:`close` disables them or :meth:`fault_reset` brings them up again."""
        self._stopped = True
        self._send_quick_stop()
        self._send_host_heartbeat()

    def _alive(self, node_id: int) -> bool:
        """The drive's heartbeat was seen recently (SDO to a dead drive would only time out)."""
        return time.monotonic() - self._drives[node_id].heartbeat <= self.options.drive_timeout

    def _wait_for_standstill(self, timeout: float) -> bool:
        """SYNC and heartbeat until every live drive reports less than STANDSTILL_RPM."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self._send(cia402.SYNC_COB_ID, b"")
            self._send_host_heartbeat()
            time.sleep(0.01)
            if all(abs(speed) < STANDSTILL_RPM for speed in self._speeds_rpm()):
                return True
        return False

    def _speeds_rpm(self) -> list[float]:
        """Each live drive's speed: from its TxPDO, or by SDO where its PDOs are dead."""
        speeds = []
        for node_id, drive in self._drives.items():
            if not self._alive(node_id):
                continue
            if drive.nmt_state == cia402.NMT_STATE_OPERATIONAL:
                speeds.append(drive.velocity / self._per_rpm[node_id])
            else:
                try:
                    speeds.append(self._sdo_rpm(node_id))
                except DriveError:
                    continue
        return speeds

    def fault_reset(self) -> bool:
        """The whole bring-up again (NMT reset communication, checks, configuration, fault reset,
        enable), so PDOs and heartbeats lost to a communication error come back; True when all
        are enabled again. Bounded: every step has its timeout or attempt count."""
        try:
            self._bring_up()
        except DriveError as exc:
            log.warning("fault reset failed: %s", exc)
            self._commanding, self._stopped = True, True
            return False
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
        counts = self.options.gearing.encoder_counts
        self._drives = {
            node_id: _DriveState(VelocityAgreement(min_increments=counts[i] / 8.0))
            for i, node_id in enumerate(self.node_ids)
        }
        self.nodes = {}
        for node_id in self.node_ids:
            node = self.network.add_node(node_id, load_dictionary(self.dcf, node_id))
            node.sdo.RESPONSE_TIMEOUT = self.options.sdo_timeout
            node.nmt.add_heartbeat_callback(functools.partial(self._on_heartbeat, node_id))
            node.emcy.add_callback(functools.partial(self._on_emcy, node_id))
            self.nodes[node_id] = node
        self._monitor = BusMonitor(self.node_ids, self._record)
        self._emcy = EmcyHistory()
        self._listening_since = math.inf  # start() listens for a second host's heartbeat from then on
        self._foreign_host_at = -math.inf
        with self._lock:
            self._faults.clear()

    def close(self) -> None:
        """Quick stop (held), standstill, then disable the drives; stop listening.

        Safe to call at any point, more than once, and when the bus or a drive is gone; the bus
        itself belongs to the caller and stays open.
        """
        if self._started:
            self._commanding = False
            self.quick_stop()
            alive = [node_id for node_id in self.node_ids if self._alive(node_id)]
            for node_id in alive:
                try:
                    self._sdo_quick_stop(node_id)
                except DriveError as exc:
                    log.info("%s", exc)
            if not self._wait_for_standstill(timeout=self.options.state_timeout):
                log.warning("drives not at standstill %g s after the quick stop", self.options.state_timeout)
            for node_id in alive:
                try:
                    self._sdo_write(node_id, cia402.CONTROLWORD, 0, cia402.CW_DISABLE_VOLTAGE, "disable voltage")
                    # A clean stop: the drive no longer watches the host, so the end of the host's
                    # heartbeat is not a communication error (a host that dies still is one).
                    self._sdo_write(node_id, cia402.CONSUMER_HEARTBEAT, 1, 0, "stop watching the host")
                except DriveError as exc:
                    log.info("%s", exc)
        if self.network.notifier is not None:
            self.network.notifier.stop(1.0)
            self.network.notifier = None
        self._started = self._commanding = False

    def __enter__(self) -> Cia402Bank:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


NMT_NAMES = {
    cia402.NMT_STATE_BOOTUP: "BOOT-UP (the drive restarted)",
    cia402.NMT_STATE_STOPPED: "STOPPED",
    cia402.NMT_STATE_PRE_OPERATIONAL: "PRE-OPERATIONAL",
}
