"""One simulated Maxon EPOS4 on a CAN bus, faithful enough that tests against it mean something.

It is a CANopen slave built on ``canopen.LocalNode`` with the object dictionary of the real
EPOS4 (``drivers/data/epos4_50_15_node1.dcf``), so SDO writes to read-only objects, to missing
objects and with wrong sizes are aborted exactly as the dictionary says. On top of it:

* NMT: boot-up message after power-on and after reset node / reset communication, then
  pre-operational; heartbeat producer from 0x1017; PDOs only in operational;
* CiA 402 state machine (:mod:`drivers.cia402`): the statusword is derived from the controlword;
* profile velocity mode: the demand ramps to the target velocity 0x60FF (clipped to 0x607F) with
  the profile acceleration/deceleration 0x6083/0x6084 [rpm/s]; the motor follows the demand
  with a first-order lag; the position actual value integrates the motor [increments];
* quick stop (ramp 0x6085, then switch on disabled as 0x605A = 2 asks) and fault reactions;
* RPDOs as mapped in 0x1400/0x1600 (any COB-ID); TPDOs as mapped in 0x1800/0x1A00, sent on SYNC
  (transmission types 1-240), as the EPOS4 does;
* heartbeat consumer (0x1016): once the host's heartbeat was seen, its loss for longer than
  the configured time is a heartbeat error (EMCY 0x8130) and the drive quick-stops into fault;
* EMCY messages on every fault, and an EMCY reset after a successful fault reset.

Injectable faults: overcurrent, a node that goes silent, dropped frames, encoder noise, and
an encoder wired the wrong way round (reported position and velocity negated).
"""

from __future__ import annotations

import logging
import math
import struct
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import can
import canopen
import numpy as np
from canopen.sdo import SdoAbortedError

from drivers import cia402
from drivers.cia402 import State
from drivers.emcy import encode_emergency

log = logging.getLogger(__name__)

DEFAULT_DCF = Path(__file__).resolve().parent.parent / "data" / "epos4_50_15_node1.dcf"
"""The EPOS4 object dictionary published by maxon (BSD-3, see drivers/data/LICENSE.epos4-dcf)."""

_VOLTAGE_ENABLED = (State.READY_TO_SWITCH_ON, State.SWITCHED_ON, State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE)
_STRUCT = {1: "<B", 2: "<H", 4: "<I"}
_SIGNED = {1: "<b", 2: "<h", 4: "<i"}


@dataclass(frozen=True)
class MotorSettings:
    """The simulated motor and encoder.

    Attributes:
        encoder_counts_per_turn: increments per motor turn (after quadrature).
        time_constant: first-order lag of the motor behind the velocity demand [s].
    """

    encoder_counts_per_turn: int = 2000
    time_constant: float = 0.01


class SimulatedNetwork(canopen.Network):
    """A canopen network whose outgoing frames pass through the node's fault injection."""

    def __init__(self, bus: can.BusABC, gate) -> None:
        super().__init__(bus)
        self._gate = gate

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        if self._gate(can_id):
            super().send_message(can_id, data, remote)


class SimulatedEpos:
    """One node; :class:`drivers.sim.SimulatedDrives` builds three and steps them."""

    def __init__(
        self,
        network: SimulatedNetwork,
        node_id: int,
        motor: MotorSettings,
        rng: np.random.Generator,
        dcf: Path = DEFAULT_DCF,
    ) -> None:
        self.node_id = node_id
        self.motor = motor
        self._rng = rng
        self._lock = threading.RLock()
        self.node = canopen.LocalNode(node_id, canopen.import_od(str(dcf), node_id=node_id))
        network.add_node(self.node)
        network.unsubscribe(cia402.NMT_COB_ID, self.node.nmt.on_command)  # we handle NMT (boot-up)
        network.subscribe(cia402.NMT_COB_ID, self._on_nmt)
        network.subscribe(cia402.SYNC_COB_ID, self._on_sync)
        self.network = network
        self.node.add_write_callback(self._on_write)
        self.node.add_read_callback(self._on_read)
        self.serial_number = 0x2900_1300 + node_id  # 0x1018:4, unique per simulated drive
        # Drive state.
        self.state = State.SWITCH_ON_DISABLED
        self.nmt_state = cia402.NMT_STATE_BOOTUP
        self._controlword = 0
        self._demand_rpm = 0.0  # the profile generator's output
        self.velocity_rpm = 0.0  # the motor
        self.position = 0.0  # increments (true, before encoder faults)
        self._fault_code = 0
        self._sync_count = 0
        self._rpdo_ids: dict[int, int] = {}  # COB-ID -> RPDO number
        self._rpdos_dirty = False
        self._host_heartbeat: tuple[int, float] | None = None  # (host id, timeout s)
        self._host_seen: float | None = None
        # Injected faults.
        self.silent = False
        self.drop_probability = 0.0
        self.encoder_noise = 0.0  # standard deviation [increments]
        self.encoder_inverted = False
        self._overcurrent = False

    # -- frames out ---------------------------------------------------------------------------
    def passes(self, can_id: int) -> bool:
        """Fault injection on outgoing frames: silence and random drops."""
        if self.silent:
            return False
        return not (self.drop_probability and self._rng.random() < self.drop_probability)

    def _emergency(self, code: int) -> None:
        register = 0x00 if code == 0 else 0x01 | (0x10 if code & 0xFF00 == 0x8100 else 0)
        self.network.send_message(cia402.EMCY_BASE + self.node_id, encode_emergency(code, register))

    # -- NMT ----------------------------------------------------------------------------------
    def boot(self) -> None:
        """Power on: boot-up message, then pre-operational (and the heartbeat, if configured)."""
        with self._lock:
            self.node.nmt.send_command(cia402.NMT_RESET_COMMUNICATION)  # state 0 + boot-up frame
            self.node.nmt.send_command(cia402.NMT_PRE_OPERATIONAL)  # starts the heartbeat
            self.nmt_state = cia402.NMT_STATE_PRE_OPERATIONAL

    def _on_nmt(self, can_id: int, data: bytes, timestamp: float) -> None:
        if self.silent or len(data) < 2:
            return
        command, target = data[0], data[1]
        if target not in (0, self.node_id):
            return
        with self._lock:
            if command in (cia402.NMT_RESET_NODE, cia402.NMT_RESET_COMMUNICATION):
                if command == cia402.NMT_RESET_NODE:
                    self.node.data_store.clear()  # back to the dictionary's values
                    self._enter(State.SWITCH_ON_DISABLED)
                self._rpdo_ids.clear()
                self._host_heartbeat = None
                self._host_seen = None
                self.node.nmt.stop_heartbeat()
                self.boot()
            elif command == cia402.NMT_START:
                self.node.nmt.send_command(command)
                self.nmt_state = cia402.NMT_STATE_OPERATIONAL
                self._refresh_rpdos()
            elif command == cia402.NMT_STOP:
                self.node.nmt.send_command(command)
                self.nmt_state = cia402.NMT_STATE_STOPPED
            elif command == cia402.NMT_PRE_OPERATIONAL:
                self.node.nmt.send_command(command)
                self.nmt_state = cia402.NMT_STATE_PRE_OPERATIONAL

    # -- object dictionary --------------------------------------------------------------------
    def _read(self, index: int, subindex: int = 0, signed: bool = False) -> int:
        data = self.node.get_data(index, subindex)
        return struct.unpack(_SIGNED[len(data)] if signed else _STRUCT[len(data)], data)[0]

    def _on_read(self, index: int, subindex: int, od) -> int | None:
        """Live values of the objects that the drive computes."""
        if index == cia402.STATUSWORD:
            return self.statusword
        if index == cia402.VELOCITY_ACTUAL:
            return round(self._reported(self.velocity_rpm, noise=False))
        if index == cia402.POSITION_ACTUAL:
            counts = round(self._reported(self.position, noise=True))
            return (counts + 2**31) % 2**32 - 2**31  # INTEGER32 wraps, as on the real drive
        if index == cia402.MODES_OF_OPERATION_DISPLAY:
            return self._read(cia402.MODES_OF_OPERATION, 0, signed=True)
        if index == cia402.ERROR_CODE:
            return self._fault_code
        if index == cia402.ERROR_REGISTER:
            return 0x01 if self._fault_code else 0x00
        if index == cia402.IDENTITY and subindex == 4:
            return self.serial_number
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
                if self._host_heartbeat is not None:
                    self.network.unsubscribe(cia402.HEARTBEAT_BASE + self._host_heartbeat[0], self._on_host_heartbeat)
                self._host_heartbeat = (host, milliseconds / 1000.0) if host and milliseconds else None
                self._host_seen = None
                if self._host_heartbeat is not None:
                    self.network.subscribe(cia402.HEARTBEAT_BASE + host, self._on_host_heartbeat)
        elif (index & 0xFF00) in (cia402.RPDO_PARAMETERS, cia402.RPDO_MAPPING) and (index & 0xFF) < 4:
            self._rpdos_dirty = True  # the value is stored after this callback; step() re-reads it
        elif index == cia402.MODES_OF_OPERATION:
            (mode,) = struct.unpack("<b", data)
            if mode not in (cia402.PROFILE_VELOCITY_MODE, cia402.CYCLIC_SYNCHRONOUS_VELOCITY_MODE):
                log.info("node %d: mode of operation %d is not simulated (velocity modes only)", self.node_id, mode)

    def _on_host_heartbeat(self, can_id: int, data: bytes, timestamp: float) -> None:
        self._host_seen = time.monotonic()

    # -- CiA 402 ------------------------------------------------------------------------------
    @property
    def statusword(self) -> int:
        word = self.state.statusword_bits | cia402.SW_REMOTE
        if self.state in (
            State.READY_TO_SWITCH_ON,
            State.SWITCHED_ON,
            State.OPERATION_ENABLED,
            State.QUICK_STOP_ACTIVE,
        ):
            word |= cia402.SW_VOLTAGE_ENABLED
        if abs(self.velocity_rpm - self._target_rpm()) < 5.0:
            word |= cia402.SW_TARGET_REACHED
        return word

    def _enter(self, state: State) -> None:
        if state is not self.state:
            log.debug("node %d: %s -> %s", self.node_id, self.state.name, state.name)
        self.state = state

    def _apply_controlword(self, controlword: int) -> None:
        previous, self._controlword = self._controlword, controlword
        was_fault = self.state is State.FAULT
        if was_fault and controlword & cia402.CW_FAULT_RESET and not previous & cia402.CW_FAULT_RESET:
            if self._overcurrent:
                return  # the cause is still there: the fault stays
            self._fault_code = 0
            self._emergency(0x0000)
        self._enter(cia402.next_state(self.state, controlword, previous))

    def _fault(self, code: int) -> None:
        if self.state in (State.FAULT, State.FAULT_REACTION_ACTIVE):
            return
        self._fault_code = code
        self._enter(State.FAULT_REACTION_ACTIVE)
        self._emergency(code)

    def inject_overcurrent(self, persistent: bool = False) -> None:
        """An overcurrent fault (EMCY 0x2310); ``persistent`` keeps it until cleared."""
        with self._lock:
            self._overcurrent = persistent
            self._fault(0x2310)

    def clear_overcurrent(self) -> None:
        with self._lock:
            self._overcurrent = False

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

    def _on_rpdo(self, can_id: int, data: bytes, timestamp: float) -> None:
        if self.silent or self.nmt_state != cia402.NMT_STATE_OPERATIONAL:
            return
        number = self._rpdo_ids.get(can_id)
        if number is None:
            return
        offset = 0
        for index, subindex, bits in self._mapping(cia402.RPDO_MAPPING + number):
            size = bits // 8
            chunk = bytes(data[offset : offset + size])
            offset += size
            if len(chunk) == size:
                try:
                    self.node.set_data(index, subindex, chunk)
                except SdoAbortedError as exc:
                    log.info("node %d: RPDO write to 0x%04X failed: %s", self.node_id, index, exc)

    def _on_sync(self, can_id: int, data: bytes, timestamp: float) -> None:
        if self.silent or self.nmt_state != cia402.NMT_STATE_OPERATIONAL:
            return
        with self._lock:
            self._sync_count += 1
            for number in range(4):
                cob_id = self._read(cia402.TPDO_PARAMETERS + number, 1)
                transmission = self._read(cia402.TPDO_PARAMETERS + number, 2)
                if cob_id & cia402.PDO_DISABLED or not 1 <= transmission <= 240:
                    continue
                if self._sync_count % transmission:
                    continue
                payload = b"".join(
                    self.node.get_data(index, subindex)[: bits // 8]
                    for index, subindex, bits in self._mapping(cia402.TPDO_MAPPING + number)
                )
                self.network.send_message(cob_id & 0x7FF, payload)

    # -- physics ------------------------------------------------------------------------------
    def _target_rpm(self) -> float:
        if self.state is not State.OPERATION_ENABLED or self._controlword & cia402.CW_HALT:
            return 0.0
        target = float(self._read(cia402.TARGET_VELOCITY, 0, signed=True))
        limit = float(self._read(cia402.MAX_PROFILE_VELOCITY, 0))
        return max(-limit, min(limit, target))

    def step(self, dt: float, now: float) -> None:
        """Advance the drive by ``dt`` [s] (called by the simulation's clock thread)."""
        if self._rpdos_dirty and self.nmt_state == cia402.NMT_STATE_OPERATIONAL:
            self._rpdos_dirty = False
            self._refresh_rpdos()
        with self._lock:
            watching = self._host_heartbeat is not None and self._host_seen is not None
            if watching and now - self._host_seen > self._host_heartbeat[1]:
                self._host_seen = None
                log.info("node %d: host heartbeat lost", self.node_id)
                self._fault(0x8130)
            stopping = self.state in (State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE)
            powered = self.state is State.OPERATION_ENABLED or stopping
            target = self._target_rpm()
            if stopping:
                rate = float(self._read(cia402.QUICK_STOP_DECELERATION, 0))
            elif abs(target) > abs(self._demand_rpm) and target * self._demand_rpm >= 0.0:
                rate = float(self._read(cia402.PROFILE_ACCELERATION, 0))
            else:
                rate = float(self._read(cia402.PROFILE_DECELERATION, 0))
            if powered:
                change = target - self._demand_rpm
                self._demand_rpm += max(-rate * dt, min(rate * dt, change))
            else:
                self._demand_rpm = self.velocity_rpm  # unpowered: the motor coasts
            lag = self.motor.time_constant
            if powered:
                self.velocity_rpm += (self._demand_rpm - self.velocity_rpm) * (1.0 - math.exp(-dt / lag))
            else:
                self.velocity_rpm *= math.exp(-dt / 0.2)  # friction brings a coasting wheel to rest
            self.position += self.velocity_rpm / 60.0 * self.motor.encoder_counts_per_turn * dt
            if stopping and abs(self.velocity_rpm) < 1.0 and abs(self._demand_rpm) < 1.0:
                if self.state is State.FAULT_REACTION_ACTIVE:
                    self._enter(State.FAULT)
                elif self._read(cia402.QUICK_STOP_OPTION, 0, signed=True) in (1, 2):
                    self._enter(State.SWITCH_ON_DISABLED)
