"""One simulated CiA 402 drive on a CAN bus, presenting as the drive its object dictionary
describes (an EDS or DCF), at least as strict as a real one; :mod:`drivers.sim.epos` is the maxon
EPOS4 on it.

A CANopen slave on :class:`drivers.sim.dictionary.StrictLocalNode` with the drive's own
dictionary: SDO writes outside its limits, to read-only or missing objects, with wrong sizes, or
against CiA 301's PDO rules are aborted with their codes. On top of it:

* NMT (CiA 301): boot-up message after power-on and after reset node / reset communication,
  then pre-operational. Reset communication restores every communication object (0x1000-0x1FFF)
  to its stored value (the dictionary's: no heartbeat 0x1017 = 0, no consumer 0x1016, its own
  PDOs), and leaves the application alone: a motor turning at 0x60FF keeps turning. Reset node
  restores everything and disables the drive. PDOs only in operational.
* CiA 402 state machine (:mod:`drivers.cia402`), with the option codes of CiA 402: quick stop
  0x605A (0 coast, 1/2 ramp then disabled, 5/6 ramp and stay in QUICK STOP ACTIVE), fault
  reaction 0x605E (0 coast, 1 profile ramp, 2 quick-stop ramp), abort connection 0x6007
  (0 nothing, 1 fault, 2 disable voltage, 3 quick stop).
* Errors as the drive's error table says (:attr:`SimulatedCia402Drive.ERRORS`; CiA 301's classes
  with the safer readings of :mod:`drivers.cia301_errors` for a generic drive): a device error
  such as an overcurrent switches the power stage off at once and the motor coasts; a following
  error ramps down as 0x605E says; a communication error (the host's heartbeat lost, say)
  changes the NMT state as 0x1029 says (0: pre-operational, 1: no change, 2: stopped; a drive
  without 0x1029 goes pre-operational, CiA 301's default) and the drive as 0x6007 says; a warning
  sets statusword bit 7 and changes nothing else. Each sends its EMCY and sets 0x603F (where the
  drive has it) and the error register 0x1001; a fault reset clears them (and sends EMCY 0x0000).
* Profile velocity mode in the drive's velocity unit (``velocity_unit``: motor rpm, or encoder
  increments per second): the demand ramps to 0x60FF (clipped to 0x607F where the drive has it,
  else to the motor's limit) with 0x6083/0x6084 [unit/s]; the motor follows the demand with a
  first-order lag; 0x6064 integrates the motor [increments]; 0x606C reports the speed quantized
  to one unit with measurement noise. The motion between two instants is the closed form of
  those (:func:`lagged_ramp`), so however the time is cut it is the same.
* RPDOs as mapped in 0x1400/0x1600, TPDOs as mapped in 0x1800/0x1A00 and sent on SYNC
  (transmission types 1-240).
* Heartbeat consumer 0x1016: watching starts with the first heartbeat seen after it is set
  (CiA 301), and its loss for longer than the configured time is error 0x8130.
* The dictionary agrees with the simulated motor: 0x608F position encoder resolution, the serial
  number 0x1018:04; values the drive was commissioned with (:meth:`SimulatedCia402Drive.store`:
  ramps the dictionary gives no default for) survive resets.

Injectable faults: any error code, a node that goes silent, dropped frames, encoder noise, and an
encoder wired the wrong way round (reported position and velocity negated).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import can
import canopen
import numpy as np

from drivers import cia301_errors, cia402
from drivers.cia402 import State
from drivers.cia402_settings import VELOCITY_UNITS, has_object
from drivers.emcy import encode_emergency
from drivers.object_dictionary import load_dictionary
from drivers.sim.dictionary import StrictLocalNode

log = logging.getLogger(__name__)

GENERIC_EDS = Path(__file__).resolve().parent.parent / "data" / "cia402_drive.eds"
"""A generic CiA 402 drive (ros2_canopen's test drive with 0x6007 and 0x603F; drivers/data/README.md)."""

COMMUNICATION_OBJECTS = range(0x1000, 0x2000)
COAST_TIME_CONSTANT = 0.2  # [s] friction brings an unpowered wheel to rest
_POWERED = (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE)
_VOLTAGE_ENABLED = (State.READY_TO_SWITCH_ON, State.SWITCHED_ON, *_POWERED)


@dataclass(frozen=True)
class MotorSettings:
    """The simulated motor, its encoder and the drive's speed measurement.

    Attributes:
        encoder_counts_per_turn: increments per motor turn (after quadrature).
        time_constant: first-order lag of the motor behind the velocity demand [s].
        max_motor_speed_rpm: the motor's limit, commissioned as 0x6080 [rpm].
        max_acceleration_rpm_s: commissioned as 0x60C5 [rpm/s].
        velocity_noise_rpm: standard deviation of the measured speed 0x606C before its
            quantization to 1 rpm [rpm].
    """

    encoder_counts_per_turn: int = 2000
    time_constant: float = 0.01
    max_motor_speed_rpm: int = 10000
    max_acceleration_rpm_s: int = 200_000
    velocity_noise_rpm: float = 0.5


class SimulatedNetwork(canopen.Network):
    """A canopen network whose outgoing frames pass through the node's fault injection, and
    whose every incoming frame is handled as at the instant it was on the bus:
    ``before_frame(timestamp)`` (the motors stepped up to the frame's timestamp) runs first, so
    a new target acts from its arrival on and a SYNC samples the motors as they are at the SYNC.
    ``sampled_at()`` is the instant (wall clock [s]) the motors' state is of: :meth:`send_sample`
    stamps a frame that reports it (a SYNC's TxPDO) with it, where the bus lets a sender give
    the instant (drivers.can_bus.CopyingVirtualBus.send_at; SocketCAN's kernel stamps frames at
    sending, so in the QEMU guests a late answer still carries its lateness)."""

    def __init__(self, bus: can.BusABC, gate, before_frame=lambda timestamp: None, sampled_at=None) -> None:
        super().__init__(bus)
        self._gate = gate
        self._before_frame = before_frame
        self._sampled_at = sampled_at

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        if self._gate(can_id):
            super().send_message(can_id, data, remote)

    def send_sample(self, can_id: int, data: bytes) -> None:
        """A frame of the motors' state, on the bus at the instant of that state (a real drive
        answers a SYNC at once; this thread may be handling the SYNC late)."""
        send_at = getattr(self.bus, "send_at", None)
        if send_at is None or self._sampled_at is None:
            self.send_message(can_id, data)
        elif self._gate(can_id):
            message = can.Message(is_extended_id=can_id > 0x7FF, arbitration_id=can_id, data=data)
            with self.send_lock:
                send_at(message, self._sampled_at())
            self.check()

    def notify(self, can_id: int, data: bytearray, timestamp: float) -> None:
        self._before_frame(timestamp)
        super().notify(can_id, data, timestamp)


class SimulatedCia402Drive:
    """One node; :class:`drivers.sim.SimulatedDrives` builds one per wheel and steps them."""

    ERRORS = staticmethod(cia301_errors.lookup)
    SERIAL_BASE = 0x0C1A_4020  # 0x1018:04 is this plus the node id: unique per simulated drive
    DICTIONARY = GENERIC_EDS  # the dictionary it presents unless given another
    FIXED_UNIT: str | None = None  # a make that counts in one unit only (the EPOS4: rpm)

    def __init__(
        self,
        network: SimulatedNetwork,
        node_id: int,
        motor: MotorSettings,
        rng: np.random.Generator,
        dcf: Path | None = None,
        supply_voltage: Callable[[], float] = lambda: 24.0,
        velocity_unit: str = "increments_per_s",
    ) -> None:
        """``dcf``: its dictionary (default :attr:`DICTIONARY`); ``supply_voltage``: the voltage
        at the drive's power input now [V] (0x6079, or the vendor's object); ``velocity_unit``:
        what 0x60FF, 0x606C, 0x607F count in (:attr:`FIXED_UNIT` where the make has one)."""
        velocity_unit = self.FIXED_UNIT or velocity_unit
        dcf = self.DICTIONARY if dcf is None else dcf
        if velocity_unit not in VELOCITY_UNITS:
            raise ValueError(f"velocity_unit {velocity_unit!r}: one of {', '.join(VELOCITY_UNITS)}")
        self.node_id = node_id
        self.velocity_unit = velocity_unit
        self._supply_voltage = supply_voltage
        self.motor = motor
        self.units_per_rpm = self._units_of(motor)  # the drive's velocity units per motor rpm
        self._rng = rng
        self._lock = threading.RLock()
        self.node = StrictLocalNode(node_id, load_dictionary(dcf, node_id))
        dictionary = self.node.object_dictionary
        self._has = {
            index: has_object(dictionary, index, sub)
            for index, sub in (
                (cia402.MAX_PROFILE_VELOCITY, 0),
                (cia402.ERROR_BEHAVIOUR, 1),
                (cia402.POSITION_ENCODER_RESOLUTION, 2),
            )
        }
        network.add_node(self.node)
        network.unsubscribe(cia402.NMT_COB_ID, self.node.nmt.on_command)  # we handle NMT (boot-up)
        network.subscribe(cia402.NMT_COB_ID, self._on_nmt)
        network.subscribe(cia402.SYNC_COB_ID, self._on_sync)
        self.network = network
        self.node.add_write_callback(self._on_write)
        self.node.add_read_callback(self._on_read)
        self.node.stored_callbacks.append(self._on_stored)
        self.serial_number = self.SERIAL_BASE + node_id  # 0x1018:4
        # Drive state.
        self.state = State.SWITCH_ON_DISABLED
        self.nmt_state = cia402.NMT_STATE_BOOTUP
        self._controlword = 0
        self._demand_rpm = 0.0  # the profile generator's output
        self._ramp_object = cia402.QUICK_STOP_DECELERATION  # the deceleration of a stop in progress
        self.velocity_rpm = 0.0  # the motor
        self.position = 0.0  # increments (true, before encoder faults)
        self.error_code = 0  # 0x603F
        self.error_register = 0  # 0x1001
        self._warning = False  # statusword bit 7
        self._persistent: int | None = None  # an error whose cause stays (a fault reset fails)
        self._sync_count = 0
        self._rpdo_ids: dict[int, int] = {}  # COB-ID -> RPDO number
        self._rpdos_dirty = False
        self._tpdo_version = 0  # counts stored writes of the TPDO configuration (and resets)
        self._tpdos: tuple[int, list[tuple[int, int, list[tuple[int, int, int]]]]] | None = None
        self._host_heartbeat: tuple[int, float] | None = None  # (host id, timeout s)
        self._host_seen: float | None = None
        # Injected faults.
        self.silent = False
        self.drop_probability = 0.0
        self.tpdos_dropped = False
        self.encoder_noise = 0.0  # standard deviation [increments]
        self.encoder_inverted = False
        # The parameters saved in the drive (0x1010) when it was commissioned for this motor;
        # a reset node restores them.
        self._stored: dict[int, dict[int, bytes]] = {}
        for index, subindex, value in self._commissioned():
            self.store(index, subindex, value)

    def _units_of(self, motor: MotorSettings) -> float:
        """The drive's velocity units per motor rpm with ``motor``'s encoder."""
        return 1.0 if self.velocity_unit == "rpm" else motor.encoder_counts_per_turn / 60.0

    def _commissioned(self) -> list[tuple[int, int, int]]:
        """(index, subindex, value) saved in the drive for its motor: the ramps at the motor's
        acceleration where the dictionary gives them no default (a drive then reads them as
        something), and 0x608F:02 one motor turn."""
        dictionary = self.node.object_dictionary
        ramp = round(self.motor.max_acceleration_rpm_s * self.units_per_rpm)
        values = []
        for index in (cia402.PROFILE_ACCELERATION, cia402.PROFILE_DECELERATION, cia402.QUICK_STOP_DECELERATION):
            variable = dictionary[index]
            if isinstance(variable, canopen.objectdictionary.ODVariable) and variable.default is None:
                values.append((index, 0, ramp))
        if self._has[cia402.POSITION_ENCODER_RESOLUTION]:
            values.append((cia402.POSITION_ENCODER_RESOLUTION, 2, 1))
        return values

    def store(self, index: int, subindex: int, value: int) -> None:
        """Set and save a parameter, as EPOS Studio does (it survives resets)."""
        entry = self.node.object_dictionary[index]
        variable = entry if isinstance(entry, canopen.objectdictionary.ODVariable) else entry[subindex]
        data = variable.encode_raw(value)
        self._stored.setdefault(index, {})[subindex] = data
        self.node.data_store.setdefault(index, {})[subindex] = data
        self.node.forget_values()
        self._on_stored(index, subindex)

    def speed_limit_rpm(self) -> float:
        """What 0x60FF is clipped to [motor rpm]: 0x607F where the drive has it, else the motor's
        own limit."""
        if self._has[cia402.MAX_PROFILE_VELOCITY]:
            return self._read(cia402.MAX_PROFILE_VELOCITY, 0) / self.units_per_rpm
        return float(self.motor.max_motor_speed_rpm)

    @property
    def powered(self) -> bool:
        """The power stage drives the motor (it holds or ramps it); False: the motor coasts."""
        return self.state in _POWERED

    # -- frames out ---------------------------------------------------------------------------
    def passes(self, can_id: int) -> bool:
        """Fault injection on outgoing frames: silence, dropped TxPDOs and random drops."""
        if self.silent:
            return False
        if self.tpdos_dropped and can_id & 0x780 in cia402.TPDO_BASES:
            return False
        return not (self.drop_probability and self._rng.random() < self.drop_probability)

    def _emergency(self, code: int, register: int) -> None:
        self.network.send_message(cia402.EMCY_BASE + self.node_id, encode_emergency(code, register))

    # -- NMT ----------------------------------------------------------------------------------
    def boot(self) -> None:
        """Power on: boot-up message, then pre-operational (and the heartbeat, if configured)."""
        with self._lock:
            self.node.nmt.send_command(cia402.NMT_RESET_COMMUNICATION)  # state 0 + boot-up frame
            self.node.nmt.send_command(cia402.NMT_PRE_OPERATIONAL)  # starts the heartbeat (0x1017)
            self.nmt_state = cia402.NMT_STATE_PRE_OPERATIONAL

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self.silent or len(data) < 2:
            return
        command, target = data[0], data[1]
        if target not in (0, self.node_id):
            return
        with self._lock:
            if command in (cia402.NMT_RESET_NODE, cia402.NMT_RESET_COMMUNICATION):
                self._reset(application=command == cia402.NMT_RESET_NODE)
            elif command in (cia402.NMT_START, cia402.NMT_STOP, cia402.NMT_PRE_OPERATIONAL):
                self._enter_nmt(command)

    def _enter_nmt(self, command: int) -> None:
        self.node.nmt.send_command(command)
        self.nmt_state = {
            cia402.NMT_START: cia402.NMT_STATE_OPERATIONAL,
            cia402.NMT_STOP: cia402.NMT_STATE_STOPPED,
            cia402.NMT_PRE_OPERATIONAL: cia402.NMT_STATE_PRE_OPERATIONAL,
        }[command]
        if command == cia402.NMT_START:
            self._refresh_rpdos()

    def _reset(self, application: bool) -> None:
        """NMT reset communication (0x1000-0x1FFF back to stored values) or reset node (all)."""
        self._tpdo_version += 1  # the dictionary changes below without set_data
        for index in list(self.node.data_store):
            if application or index in COMMUNICATION_OBJECTS:
                del self.node.data_store[index]
                if index in self._stored:
                    self.node.data_store[index] = dict(self._stored[index])
        if application:
            for index, values in self._stored.items():
                self.node.data_store[index] = dict(values)
        self.node.forget_values()
        if application:
            self._enter(State.SWITCH_ON_DISABLED)
            self._demand_rpm = 0.0
            self._controlword = 0
            self.error_code = self.error_register = 0
            self._warning = False
        for can_id in list(self._rpdo_ids):
            self.network.unsubscribe(can_id, self._on_rpdo)
        self._rpdo_ids.clear()
        self._watch_host(None)
        self.node.nmt.stop_heartbeat()
        self.boot()

    # -- object dictionary --------------------------------------------------------------------
    def _read(self, index: int, subindex: int = 0) -> int:
        return self.node.value(index, subindex)

    def _on_read(self, index: int, subindex: int, od) -> int | None:
        """Live values of the objects that the drive computes."""
        if index == cia402.STATUSWORD:
            return self.statusword
        if index == cia402.VELOCITY_ACTUAL:
            noise = (
                float(self._rng.normal(0.0, self.motor.velocity_noise_rpm)) if self.motor.velocity_noise_rpm else 0.0
            )
            return round(self._reported(self.velocity_rpm + noise, noise=False) * self.units_per_rpm)
        if index == cia402.POSITION_ACTUAL:
            counts = round(self._reported(self.position, noise=True))
            return (counts + 2**31) % 2**32 - 2**31  # INTEGER32 wraps, as on the real drive
        if index == cia402.MODES_OF_OPERATION_DISPLAY:
            return self._read(cia402.MODES_OF_OPERATION, 0)
        if index == cia402.ERROR_CODE:
            return self.error_code
        if index == cia402.ERROR_REGISTER:
            return self.error_register
        if index == cia402.IDENTITY and subindex == 4:
            return self.serial_number
        if index == cia402.POSITION_ENCODER_RESOLUTION and subindex == 1:
            return self.motor.encoder_counts_per_turn * self._read(cia402.POSITION_ENCODER_RESOLUTION, 2)
        if index == cia402.DC_LINK_VOLTAGE:
            return round(self._supply_voltage() * 1000.0)  # [mV]
        return None

    def _reported(self, value: float, noise: bool) -> float:
        if self.encoder_inverted:
            value = -value
        if noise and self.encoder_noise:
            value += float(self._rng.normal(0.0, self.encoder_noise))
        return value

    def _on_write(self, index: int, subindex: int, od, data: bytes) -> None:
        """Side effects of writes (by SDO or RPDO); the value itself is stored by LocalNode."""
        if index == cia402.CONTROLWORD:
            (controlword,) = struct.unpack("<H", data)
            with self._lock:
                self._apply_controlword(controlword)
        elif index == cia402.CONSUMER_HEARTBEAT and subindex == 1:
            (value,) = struct.unpack("<I", data)
            host, milliseconds = (value >> 16) & 0xFF, value & 0xFFFF
            with self._lock:
                self._watch_host((host, milliseconds / 1000.0) if host and milliseconds else None)
        elif (index & 0xFF00) in (cia402.RPDO_PARAMETERS, cia402.RPDO_MAPPING) and (index & 0xFF) < 4:
            self._rpdos_dirty = True  # the value is stored after this callback; step() re-reads it
        elif index == cia402.MODES_OF_OPERATION:
            (mode,) = struct.unpack("<b", data)
            if mode != cia402.PROFILE_VELOCITY_MODE:
                log.info("node %d: mode of operation %d is not simulated (profile velocity only)", self.node_id, mode)

    def _watch_host(self, host: tuple[int, float] | None) -> None:
        if self._host_heartbeat is not None:
            self.network.unsubscribe(cia402.HEARTBEAT_BASE + self._host_heartbeat[0], self._on_host_heartbeat)
        self._host_heartbeat, self._host_seen = host, None
        if host is not None:
            self.network.subscribe(cia402.HEARTBEAT_BASE + host[0], self._on_host_heartbeat)

    def _on_host_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        self._host_seen = time.monotonic()

    # -- CiA 402 ------------------------------------------------------------------------------
    @property
    def statusword(self) -> int:
        word = self.state.statusword_bits | cia402.SW_REMOTE
        if self.state in _VOLTAGE_ENABLED:
            word |= cia402.SW_VOLTAGE_ENABLED
        if self._warning:
            word |= cia402.SW_WARNING
        if abs(self.velocity_rpm - self._target_rpm()) < 5.0:
            word |= cia402.SW_TARGET_REACHED
        return word

    def _enter(self, state: State) -> None:
        if state is not self.state:
            log.debug("node %d: %s -> %s", self.node_id, self.state.name, state.name)
        self.state = state

    def _apply_controlword(self, controlword: int) -> None:
        previous, self._controlword = self._controlword, controlword
        if controlword & cia402.CW_FAULT_RESET and not previous & cia402.CW_FAULT_RESET:
            if self._persistent is not None:
                return  # the cause is still there: the error stays
            if self.error_code or self._warning:
                self.error_code = self.error_register = 0
                self._warning = False
                self._emergency(0x0000, 0x00)
        state = cia402.next_state(self.state, controlword, previous)
        holds = self._read(cia402.QUICK_STOP_OPTION) in (5, 6)
        if self.state is State.QUICK_STOP_ACTIVE and state is State.OPERATION_ENABLED and not holds:
            return  # CiA 402 transition 16 exists only for the options that stay in QUICK STOP
        if state is State.QUICK_STOP_ACTIVE and self.state is not State.QUICK_STOP_ACTIVE:
            self._quick_stop()
        else:
            self._enter(state)

    def _quick_stop(self) -> None:
        """Quick stop command in OPERATION ENABLED, as 0x605A says."""
        option = self._read(cia402.QUICK_STOP_OPTION)
        if option == 0:
            self._enter(State.SWITCH_ON_DISABLED)  # disable drive function: the motor coasts
            return
        slow = option in (1, 5)
        self._ramp_object = cia402.PROFILE_DECELERATION if slow else cia402.QUICK_STOP_DECELERATION
        self._enter(State.QUICK_STOP_ACTIVE)

    def inject_error(self, code: int, persistent: bool = False) -> None:
        """The drive detects error ``code`` and reacts as maxon's table says; ``persistent``
        keeps the cause until :meth:`clear_error` (a fault reset then fails)."""
        with self._lock:
            if persistent:
                self._persistent = code
            self._error(code)

    def clear_error(self) -> None:
        with self._lock:
            self._persistent = None

    def _error(self, code: int) -> None:
        row = self.ERRORS(code)
        if row.is_warning:
            self._warning = True
            self._emergency(code, self.error_register)
            return
        self.error_code = code
        self.error_register |= cia301_errors.GENERIC | row.register
        self._emergency(code, self.error_register)
        if row.reaction == cia301_errors.NO_SECURE_MOVEMENT:
            self._enter(State.FAULT)  # power stage off at once: the motor coasts
        elif row.reaction == cia301_errors.FAULT_REACTION:
            self._fault_reaction()
        else:
            self._communication_error()

    def _fault_reaction(self) -> None:
        if self.state in (State.FAULT, State.FAULT_REACTION_ACTIVE):
            return
        option = self._read(cia402.FAULT_REACTION_OPTION)
        if option == 0 or not self.powered:
            self._enter(State.FAULT)
            return
        self._ramp_object = cia402.PROFILE_DECELERATION if option == 1 else cia402.QUICK_STOP_DECELERATION
        self._enter(State.FAULT_REACTION_ACTIVE)

    def _communication_error(self) -> None:
        behaviour = self._read(cia402.ERROR_BEHAVIOUR, 1) if self._has[cia402.ERROR_BEHAVIOUR] else 0
        if behaviour == 0 and self.nmt_state == cia402.NMT_STATE_OPERATIONAL:
            self._enter_nmt(cia402.NMT_PRE_OPERATIONAL)
        elif behaviour == 2:
            self._enter_nmt(cia402.NMT_STOP)
        option = self._read(cia402.ABORT_CONNECTION_OPTION)
        if option == 1:
            self._fault_reaction()
        elif option == 2:
            self._enter(cia402.next_state(self.state, cia402.CW_DISABLE_VOLTAGE, self._controlword))
        elif option == 3:
            if self.state is State.OPERATION_ENABLED:
                self._quick_stop()
            else:
                self._enter(cia402.next_state(self.state, cia402.CW_QUICK_STOP, self._controlword))

    def inject_overcurrent(self, persistent: bool = False) -> None:
        """An overcurrent (error 0x2310): the power stage switches off, the motor coasts."""
        self.inject_error(0x2310, persistent)

    def clear_overcurrent(self) -> None:
        self.clear_error()

    # -- PDOs ---------------------------------------------------------------------------------
    def _mapping(self, mapping_index: int) -> list[tuple[int, int, int]]:
        count = self._read(mapping_index, 0)
        entries = []
        for sub in range(1, count + 1):
            value = self._read(mapping_index, sub)
            entries.append((value >> 16, (value >> 8) & 0xFF, value & 0xFF))
        return entries

    def _refresh_rpdos(self) -> None:
        with self._lock:
            for can_id in list(self._rpdo_ids):
                self.network.unsubscribe(can_id, self._on_rpdo)
            self._rpdo_ids.clear()
            for number in range(4):
                cob_id = self._read(cia402.RPDO_PARAMETERS + number, 1)
                if not cob_id & cia402.PDO_DISABLED:
                    self._rpdo_ids[cob_id & 0x7FF] = number
                    self.network.subscribe(cob_id & 0x7FF, self._on_rpdo)

    def _on_rpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self.silent or self.nmt_state != cia402.NMT_STATE_OPERATIONAL:
            return
        number = self._rpdo_ids.get(can_id)
        if number is None:
            return
        entries = self._mapping(cia402.RPDO_MAPPING + number)
        if len(data) < sum(bits // 8 for _, _, bits in entries):
            self._error(0x8210)  # CAN PDO length error
            return
        offset = 0
        for index, subindex, bits in entries:
            size = bits // 8
            chunk = bytes(data[offset : offset + size])
            offset += size
            try:
                self.node.set_data(index, subindex, chunk)
            except canopen.SdoAbortedError as exc:
                log.info("node %d: RPDO write to 0x%04X failed: %s", self.node_id, index, exc)

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self.silent or self.nmt_state != cia402.NMT_STATE_OPERATIONAL:
            return
        with self._lock:
            self._sync_count += 1
            for cob_id, transmission, mapping in self._synchronous_tpdos():
                if self._sync_count % transmission:
                    continue
                payload = b"".join(self.node.get_data(index, sub)[: bits // 8] for index, sub, bits in mapping)
                self.network.send_sample(cob_id, payload)

    def _synchronous_tpdos(self) -> list[tuple[int, int, list[tuple[int, int, int]]]]:
        """(CAN id, transmission type, mapping) of each valid synchronous TPDO, as the dictionary
        holds them now. Read again after any write to 0x1800-0x1803 or 0x1A00-0x1A03 (or a
        reset): a write marks the table stale only once it is stored, so a table read while a
        write is under way is read again at the next SYNC."""
        version = self._tpdo_version
        if self._tpdos is None or self._tpdos[0] != version:
            table = []
            for number in range(4):
                cob_id = self._read(cia402.TPDO_PARAMETERS + number, 1)
                transmission = self._read(cia402.TPDO_PARAMETERS + number, 2)
                if cob_id & cia402.PDO_DISABLED or not 1 <= transmission <= 240:
                    continue
                table.append((cob_id & 0x7FF, transmission, self._mapping(cia402.TPDO_MAPPING + number)))
            self._tpdos = (version, table)
        return self._tpdos[1]

    def _on_stored(self, index: int, subindex: int) -> None:
        """After a write is stored (StrictLocalNode): TPDO configuration changes mark the table."""
        if cia402.TPDO_PARAMETERS <= index < cia402.TPDO_PARAMETERS + 4 or (
            cia402.TPDO_MAPPING <= index < cia402.TPDO_MAPPING + 4
        ):
            self._tpdo_version += 1

    # -- physics ------------------------------------------------------------------------------
    def _target_rpm(self) -> float:
        if self.state is not State.OPERATION_ENABLED or self._controlword & cia402.CW_HALT:
            return 0.0
        target = self._read(cia402.TARGET_VELOCITY, 0) / self.units_per_rpm
        limit = self.speed_limit_rpm()
        return max(-limit, min(limit, target))

    @property
    def demand_rpm(self) -> float:
        """The profile generator's output [motor rpm]: what the motor follows."""
        return self._demand_rpm

    def host_deadline(self) -> float | None:
        """When the host's heartbeat, unless one comes first, is lost (monotonic [s]), or None
        while it is not watched: the clock steps the drive then, so the loss acts on time."""
        host, seen = self._host_heartbeat, self._host_seen
        return seen + host[1] if host is not None and seen is not None else None

    def advance(self, gap: float, end: float) -> None:
        """Advance the drive by ``gap`` [s] to monotonic ``end``: the motion's closed form over
        the gap, cut at a host heartbeat deadline in it (the loss acts from the deadline on)."""
        if self._rpdos_dirty and self.nmt_state == cia402.NMT_STATE_OPERATIONAL:
            self._rpdos_dirty = False
            self._refresh_rpdos()
        with self._lock:
            deadline = self.host_deadline()
            if deadline is not None and end - gap < deadline < end:
                self._move(deadline - (end - gap))
                gap = end - deadline
            if deadline is not None and end > deadline:
                self._host_seen = None  # watching again from the next heartbeat seen
                log.info("node %d: host heartbeat lost", self.node_id)
                self._error(0x8130)
            self._move(gap)

    def _move(self, dt: float) -> None:
        """The demand, motor speed and position ``dt`` [s] on, in the drive's present state; a
        stop that brought the motor below 1 rpm then ends (its state's next, as 0x605A says)."""
        stopping = self.state in (State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE)
        counts_per_rpm_s = self.motor.encoder_counts_per_turn / 60.0
        if not self.powered:  # the motor coasts, the demand follows it
            decay = math.exp(-dt / COAST_TIME_CONSTANT)
            self.position += counts_per_rpm_s * self.velocity_rpm * COAST_TIME_CONSTANT * (1.0 - decay)
            self.velocity_rpm *= decay
            self._demand_rpm = self.velocity_rpm
            return
        target, tau = self._target_rpm(), self.motor.time_constant
        if stopping:
            ramp = self._read(self._ramp_object, 0) / self.units_per_rpm
            acceleration = deceleration = ramp
        else:
            acceleration = self._read(cia402.PROFILE_ACCELERATION, 0) / self.units_per_rpm
            deceleration = self._read(cia402.PROFILE_DECELERATION, 0) / self.units_per_rpm
        demand, velocity, turned = self._demand_rpm, self.velocity_rpm, 0.0
        left = dt
        while True:
            # The demand's next stretch: towards the target at the acceleration while it moves
            # away from zero, else at the deceleration; a demand of the other sign first goes
            # to zero.
            speeding_up = abs(target) > abs(demand) and target * demand >= 0.0
            rate = acceleration if speeding_up else deceleration
            until = 0.0 if target * demand < 0.0 else target
            if rate <= 0.0 or until == demand:  # the demand holds for the rest of the gap
                velocity, moved = lagged_ramp(demand, 0.0, velocity, tau, left)
                turned += moved
                break
            slope, span = math.copysign(rate, until - demand), abs(until - demand) / rate
            if span >= left:  # the gap ends within the stretch
                velocity, moved = lagged_ramp(demand, slope, velocity, tau, left)
                turned += moved
                demand += slope * left
                break
            velocity, moved = lagged_ramp(demand, slope, velocity, tau, span)
            turned += moved
            demand, left = until, left - span
        self._demand_rpm, self.velocity_rpm = demand, velocity
        self.position += counts_per_rpm_s * turned
        if stopping and abs(velocity) < 1.0 and abs(demand) < 1.0:
            if self.state is State.FAULT_REACTION_ACTIVE:
                self._enter(State.FAULT)
            elif self._read(cia402.QUICK_STOP_OPTION, 0) in (1, 2):
                self._enter(State.SWITCH_ON_DISABLED)

    def set_motor(self, **changes) -> None:
        """Change the simulated motor (:class:`MotorSettings` fields); the dictionary follows."""
        self.motor = dataclasses.replace(self.motor, **changes)
        self.units_per_rpm = self._units_of(self.motor)


def lagged_ramp(demand: float, slope: float, velocity: float, tau: float, dt: float) -> tuple[float, float]:
    """A motor of first-order lag ``tau`` [s] at ``velocity`` following a demand that starts at
    ``demand`` and changes by ``slope`` [rpm/s], ``dt`` [s] on: (its speed [rpm], how far it
    turned [rpm·s]), exactly (v' = (d - v) / τ with d = d₀ + σ t)."""
    decay = math.exp(-dt / tau)
    offset = velocity - demand + slope * tau  # v(t) = d(t) - σ τ + offset e^(-t/τ)
    speed = demand + slope * dt - slope * tau + offset * decay
    turned = demand * dt + 0.5 * slope * dt * dt - slope * tau * dt + offset * tau * (1.0 - decay)
    return speed, turned
