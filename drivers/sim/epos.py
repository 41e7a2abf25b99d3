"""One simulated maxon EPOS4 on a CAN bus, at least as strict as the real one: the simulated CiA
402 drive (:mod:`drivers.sim.cia402_drive`) with the object dictionary of the real EPOS4
(``drivers/data/epos4_50_15_node1.dcf``) and what maxon's firmware does besides:

* errors as maxon's table says (:mod:`drivers.epos4_errors`), warnings included (statusword bit
  7, an EMCY, nothing else);
* velocities in rpm (0x60A9);
* the dictionary agrees with the simulated motor: 0x3000:05 main sensor resolution, 0x3010:01
  encoder pulses, no gear in the drive (0x3003), 0x6080 max motor speed, 0x60C5 max
  acceleration, 0x3000:06 max system speed, 0x2200:01 the supply voltage [0.1 V]. Values
  stored in the drive (commissioning) replace the DCF's and survive resets; a 0x607F above the
  max system speed is refused.
"""

from __future__ import annotations

import struct
from pathlib import Path

import canopen

from drivers import cia402, epos4_errors
from drivers.sim.cia402_drive import MotorSettings, SimulatedCia402Drive, SimulatedNetwork

__all__ = ["DEFAULT_DCF", "MotorSettings", "SimulatedEpos", "SimulatedNetwork"]

DEFAULT_DCF = Path(__file__).resolve().parent.parent / "data" / "epos4_50_15_node1.dcf"
"""The EPOS4 object dictionary published by maxon (BSD-3, see drivers/data/LICENSE.epos4-dcf)."""


class SimulatedEpos(SimulatedCia402Drive):
    """One EPOS4 node; :class:`drivers.sim.SimulatedDrives` builds one per wheel and steps them."""

    ERRORS = staticmethod(epos4_errors.lookup)
    SERIAL_BASE = 0x2900_1300
    DICTIONARY = DEFAULT_DCF
    FIXED_UNIT = "rpm"  # 0x60A9

    def _commissioned(self) -> list[tuple[int, int, int]]:
        """maxon's DCF is a drive set up for another motor (1300 rpm, a 26:1 gear): these replace
        its values, as EPOS Studio saves them (0x1010) for this motor."""
        return [
            (cia402.GEAR_CONFIGURATION, 1, 1),
            (cia402.GEAR_CONFIGURATION, 2, 1),
            (cia402.GEAR_CONFIGURATION, 3, 100_000),
            (cia402.MAX_MOTOR_SPEED, 0, self.motor.max_motor_speed_rpm),
            (cia402.MAX_ACCELERATION, 0, self.motor.max_acceleration_rpm_s),
        ]

    @property
    def max_system_speed_rpm(self) -> int:
        """0x3000:06: what the motor and the gear input may do [rpm]."""
        return min(self._read(cia402.MAX_MOTOR_SPEED), self._read(cia402.GEAR_CONFIGURATION, 3))

    def _on_read(self, index: int, subindex: int, od) -> int | None:
        value = super()._on_read(index, subindex, od)  # the statusword and actual values first: each SYNC
        if value is not None:
            return value
        if index == cia402.AXIS_CONFIGURATION and subindex == 5:
            return self.motor.encoder_counts_per_turn
        if index == cia402.AXIS_CONFIGURATION and subindex == 6:
            return self.max_system_speed_rpm
        if index == cia402.POWER_SUPPLY and subindex == 1:
            return min(0xFFFF, round(self._supply_voltage() / cia402.SUPPLY_VOLTAGE_UNIT_V))
        if index == cia402.ENCODER_1 and subindex == 1:
            return self.motor.encoder_counts_per_turn // 4
        return None

    def _on_write(self, index: int, subindex: int, od, data: bytes) -> None:
        if index == cia402.MAX_PROFILE_VELOCITY:
            (rpm,) = struct.unpack("<I", data)
            if rpm > self.max_system_speed_rpm:
                raise canopen.SdoAbortedError(0x06090030)  # above what the motor may do
        super()._on_write(index, subindex, od, data)
