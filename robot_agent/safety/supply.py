"""The battery: what the drives' supply voltage means for the robot (pure logic, no I/O).

Two thresholds from the robot file's ``[drives]`` (``low_supply_warning_v``,
``low_supply_hold_v``): below the first the robot warns (once per fall below it) and drives on;
below the second it holds, as a stop of its own that only an operator's resume clears (a
battery that recovers a little once the wheels stand still must not set the robot off again by
itself). A voltage that cannot be read holds nothing: the drives' own undervoltage supervision
(EPOS4 0x2201:01) still faults them.

Units: V.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SupplyLimits:
    """``warning_v``: warn below [V]; ``hold_v``: hold below [V]; None: no such threshold."""

    warning_v: float | None = None
    hold_v: float | None = None


@dataclass(frozen=True)
class SupplyReading:
    """What one voltage means: ``hold`` (the reason to hold) and ``warning`` (a line to log)."""

    hold: str | None = None
    warning: str | None = None


class SupplyWatch:
    """Turns the newest voltage into a hold or a warning, each said once per fall below its
    threshold (a warning again only after the voltage was back above it)."""

    def __init__(self, limits: SupplyLimits) -> None:
        self.limits = limits
        self._warned = False
        self._held = False

    def check(self, volts: float | None) -> SupplyReading:
        limits = self.limits
        if volts is None:
            return SupplyReading()
        hold = warning = None
        below_warning = limits.warning_v is not None and volts < limits.warning_v
        if below_warning and not self._warned:
            warning = f"supply {volts:.1f} V, below the warning level {limits.warning_v:g} V: charge the battery soon"
        self._warned = below_warning
        below_hold = limits.hold_v is not None and volts < limits.hold_v
        if below_hold and not self._held:
            hold = f"supply {volts:.1f} V below {limits.hold_v:g} V: charge or swap the battery"
        self._held = below_hold
        return SupplyReading(hold, warning)
