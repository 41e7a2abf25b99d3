"""Whether a drive's reported speed agrees with its own encoder: a wrong velocity unit, or a
velocity sensor that is not the position sensor's, seen while the wheel turns.

A CiA 402 drive counts its velocities in a unit that the robot file states (``[drives]
velocity_unit``); where the drive has no 0x60A9 to check it by, a wrong statement would scale
every setpoint by the ratio of the units (motor rpm against encoder increments per second is a
factor of ``encoder_counts_per_turn`` / 60: 33 for a 2000-increment encoder). The position
0x6064 is in increments whatever the unit, so the reported speed, integrated over a window, must
match what the encoder turned in it. :class:`VelocityAgreement` keeps that sum per drive.

The samples are timed by the frames' own timestamps (python-can's at sending on its virtual
bus, the kernel's on SocketCAN: when the drive sent them), not by when the host's thread handled
them: after a stall of that thread, a burst of old reports would otherwise put the whole stall
into the first of them (7-26 times the encoder's travel in the emulated guest: a false fault).
A gap of more than :data:`MAX_GAP_S` between two reports (a drive that paused, a clock that
stepped) starts the window again. Windows are long enough (:data:`WINDOW_S`) that timing noise
cannot make a factor of :data:`FACTOR` out of a right unit; units closer than that are not told
apart, and are close enough not to run away. Pure: samples in, a ratio out.
"""

from __future__ import annotations

WINDOW_S = 0.2  # [s] of samples per comparison
FACTOR = 3.0  # a speed this many times more or less than the encoder's is a disagreement
MAX_GAP_S = 0.5  # [s] between two reports: longer, and the window starts again


class VelocityAgreement:
    """One drive's running comparison of its reported speed with its encoder.

    Args:
        min_increments: the least encoder travel (or reported travel) in a window for the two to
            be compared [increments]; below it, quantization and noise decide the ratio.
    """

    def __init__(self, min_increments: float) -> None:
        self.min_increments = min_increments
        self.reset()

    def reset(self) -> None:
        """Forget the window (the wheels were stopped or the drives brought up again)."""
        self._start: tuple[float, int] | None = None  # (time [s], counts) at the window's start
        self._last: tuple[float, float] | None = None  # (time [s], speed [increments/s]) of the last sample
        self._reported = 0.0  # the reported speed integrated over the window [increments]

    def sample(self, now: float, counts: int, speed: float) -> float | None:
        """A report sent at ``now`` [s]: the encoder at ``counts`` [increments] and the reported speed
        ``speed`` [increments/s]. Returns the ratio reported/encoder travel when a window closes
        with the two more than :data:`FACTOR` apart (a disagreement), else None."""
        if self._start is None or self._last is None:
            self._start, self._last = (now, counts), (now, speed)
            return None
        last_time, last_speed = self._last
        if not 0.0 <= now - last_time <= MAX_GAP_S:
            self.reset()
            return self.sample(now, counts, speed)
        self._reported += 0.5 * (speed + last_speed) * (now - last_time)  # trapezoid
        self._last = (now, speed)
        start_time, start_counts = self._start
        if now - start_time < WINDOW_S:
            return None
        travelled, reported = float(counts - start_counts), self._reported
        self._start, self._reported = (now, counts), 0.0
        if max(abs(travelled), abs(reported)) < self.min_increments:
            return None
        if travelled * reported <= 0.0:  # one stands or they turn opposite ways
            return 0.0 if travelled else float("inf")
        ratio = reported / travelled
        return ratio if not 1.0 / FACTOR <= ratio <= FACTOR else None
