"""Whether a drive's reported speed agrees with its own encoder: a wrong velocity unit, or a
velocity sensor that is not the position sensor's, seen while the wheel turns steadily.

A CiA 402 drive counts its velocities in a unit that the robot file states (``[drives]
velocity_unit``); where the drive has no 0x60A9 to check it by, a wrong statement would scale
every setpoint by the ratio of the units (motor rpm against encoder increments per second is a
factor of ``encoder_counts_per_turn`` / 60: 33 for a 2000-increment encoder). The position
0x6064 is in increments whatever the unit, so over a window the encoder's rate must match the
reported speed. :class:`VelocityAgreement` compares the two per drive.

What it is robust to (each seen in the emulated guests as a false fault before):

* **time**: each report is timed by its frame's own timestamp (python-can's at sending on its
  virtual bus, the kernel's on SocketCAN: when the drive sent it), not by when the host's thread
  handled it, which after a stall of that thread is a burst of old reports at one instant; the
  encoder's rate is taken between the timestamps of the positions' own frames, so a position
  frame lost in a flood only lengthens the window;
* **sparse reports**: a slow loop asks for few (one or two a window in the guest), and a rate
  compared with a speed sampled at a start or a stop is anything; a window counts only when at
  least :data:`MIN_SPEEDS` reported speeds agree with each other within :data:`STEADY` (the wheel
  turns steadily), which is where a wrong unit shows as plainly as anywhere;
* **motion between reports**: an overloaded host toggling between running and holding turns a
  wheel for a cycle between two reports that both find it standing: reported speeds of 0, all
  alike, against the encoder's travel. So the encoder must be steady too: its rate between each
  two positions of the window within :data:`STEADY` of the window's (or, over intervals too
  short for that, within one increment of it), as it is when a wheel turns steadily and its
  speed reads 0 (another sensor, or none), which stays a disagreement.

A gap of more than :data:`MAX_GAP_S` between two positions (a drive that paused, a clock that
stepped) starts the window again; units closer than :data:`FACTOR` are not told apart, and are
close enough not to run away. Pure: samples in, a ratio out.
"""

from __future__ import annotations

import itertools

WINDOW_S = 0.2  # [s] of encoder travel per comparison, at the least
FACTOR = 3.0  # a speed this many times more or less than the encoder's is a disagreement
MAX_GAP_S = 0.5  # [s] between two positions: longer, and the window starts again
MIN_SPEEDS = 3  # reported speeds a window needs to count
STEADY = 0.25  # the reported speeds of a window within this fraction of their mean


class VelocityAgreement:
    """One drive's running comparison of its reported speed with its encoder's rate.

    Args:
        min_increments: the least encoder travel (or reported travel) in a window for the two to
            be compared [increments]; below it, quantization and noise decide the ratio.
    """

    def __init__(self, min_increments: float) -> None:
        self.min_increments = min_increments
        self.reset()

    def reset(self) -> None:
        """Forget the window (the wheels were stopped or the drives brought up again)."""
        self._positions: list[tuple[float, int]] = []  # (time [s], counts) of the window, its start first
        self._speeds: list[float] = []  # reported speeds in the window [increments/s]

    def sample(self, position_time: float, counts: int, speed: float) -> float | None:
        """A reported ``speed`` [increments/s], with the newest position ``counts`` [increments]
        and the timestamp ``position_time`` [s] of its frame. Returns the ratio of the reported
        speed to the encoder's rate when a steady window closes with them more than
        :data:`FACTOR` apart (a disagreement), else None."""
        positions = self._positions
        if not positions or not 0.0 <= position_time - positions[-1][0] <= MAX_GAP_S:
            self._positions, self._speeds = [(position_time, counts)], [speed]
            return None
        self._speeds.append(speed)
        if position_time > positions[-1][0]:  # a position repeated by a speed-only report adds nothing
            positions.append((position_time, counts))
        start_time, start_counts = positions[0]
        span = position_time - start_time
        if span < WINDOW_S:
            return None
        speeds, travelled = self._speeds, float(counts - start_counts)
        self._positions, self._speeds = [(position_time, counts)], [speed]
        mean = sum(speeds) / len(speeds)
        steady = len(speeds) >= MIN_SPEEDS and all(abs(value - mean) <= STEADY * abs(mean) for value in speeds)
        if not steady or not _steady_encoder(positions, travelled / span):
            return None
        if max(abs(travelled), abs(mean) * span) < self.min_increments:
            return None
        if travelled * mean <= 0.0:  # the encoder stands, or turns the other way
            return float("inf") if travelled == 0.0 else 0.0
        ratio = mean * span / travelled
        return ratio if not 1.0 / FACTOR <= ratio <= FACTOR else None


def _steady_encoder(positions: list[tuple[float, int]], rate: float) -> bool:
    """Whether the encoder turned at ``rate`` [increments/s] all through ``positions`` ((time [s],
    counts), oldest first): between each two, its travel within :data:`STEADY` of ``rate``'s over
    that interval, or within one increment of it (quantization, over a short interval)."""
    for (t0, c0), (t1, c1) in itertools.pairwise(positions):
        expected = rate * (t1 - t0)
        if abs((c1 - c0) - expected) > max(STEADY * abs(expected), 1.0):
            return False
    return True
