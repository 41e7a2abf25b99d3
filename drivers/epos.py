"""The driver of the maxon EPOS4 wheel drives: the CiA 402 driver (:mod:`drivers.cia402_drives`)
with what the EPOS4 has besides the standard objects.

Everything the CiA 402 driver promises holds as it is (bring-up with a zero setpoint, the host
heartbeat from the loop, quick stop, fault reactions; see its module docstring). What is maxon's:

* step 2 of the bring-up checks the drive's own settings on maxon's objects
  (:func:`drivers.epos_settings.settings_problem`): velocity unit 0x60A9 (rpm), main sensor
  resolution 0x3000:05 (``encoder_counts_per_turn``), no gear in the drive (0x3003: the driver
  converts with its own gear ratio), 0x607F at most max motor speed 0x6080 and max system speed
  0x3000:06, 0x6083/0x6084/0x6085 at most max acceleration 0x60C5, and the serial numbers
  0x1018:04 when the robot file names them;
* step 3 writes :func:`drivers.epos_settings.configuration` (0x607F and 0x1029 always);
* EMCYs are named, and warnings told from errors, by maxon's table (:mod:`drivers.epos4_errors`);
* the supply voltage is 0x2200:01, the encoder resolution 0x3000:05;
* the drives' dictionary is maxon's DCF unless the robot file names another.
"""

from __future__ import annotations

import functools
import logging

from drivers import cia402, epos4_errors
from drivers.cia402_drives import NMT_NAMES, STANDSTILL_RPM, Cia402Bank
from drivers.epos_settings import EposOptions, configuration, settings_problem

__all__ = ["NMT_NAMES", "STANDSTILL_RPM", "EposBank"]

log = logging.getLogger(__name__)


class EposBank(Cia402Bank):
    """The EPOS4 drives of one robot (one per wheel, in wheel order), as one object."""

    OPTIONS = EposOptions
    DEVICE = "EPOS node"
    ERRORS = staticmethod(epos4_errors.lookup)

    def _configuration(self, position: int) -> list[tuple[int, int, int]]:
        assert isinstance(self.options, EposOptions)
        return configuration(self.options, position)

    def _settings_problem(self, position: int, node_id: int, writes: list[tuple[int, int, int]]) -> str | None:
        assert isinstance(self.options, EposOptions)
        return settings_problem(self.options, functools.partial(self._sdo_read, node_id), position, writes)

    def _resolution(self, node_id: int) -> tuple[int | None, str, str]:
        return self._sdo_read(node_id, cia402.AXIS_CONFIGURATION, 5), "0x3000:05", "main sensor resolution"

    def _supply_volts(self, node_id: int) -> float | None:
        """0x2200:01 (:data:`drivers.cia402.SUPPLY_VOLTAGE_UNIT_V`); a reading above the EPOS4's
        highest overvoltage limit is implausible (a drive in another unit) and ignored."""
        volts = self._sdo_read(node_id, cia402.POWER_SUPPLY, 1) * cia402.SUPPLY_VOLTAGE_UNIT_V
        if volts > cia402.MAX_SUPPLY_V:
            log.warning(
                "EPOS node %d: supply voltage reads %.1f V (0x2200:01 taken in 0.1 V), above the EPOS4's %g V: ignored",
                node_id, volts, cia402.MAX_SUPPLY_V,
            )  # fmt: skip
            return None
        return volts
