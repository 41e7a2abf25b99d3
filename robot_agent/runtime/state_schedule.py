"""When a robot publishes its state message: at the fleet's state rate, and at once on a change.

The control loop runs at 1/δ (50 Hz at the default δ); its state message (pose, errors, safety
state: :class:`comms.messages.RobotState`) is for the leader, which waits for its followers, and
for operators' tools. At every cycle a leader of ten robots decoded 450 states a second, and each
robot spent a tenth of its cycle on telemetry. So a state goes out when

* its safety state differs from the last one published (a follower that holds, stops or faults
  is known to the leader in the cycle that made it so, not a state period later), or
* one state period has passed since the last one (the pose and errors, and a heartbeat the
  leader's ``follower_timeout_s`` watches: three periods or more, the configuration demands).

The run log keeps every cycle. Pure logic: the caller passes its monotonic time.
"""

from __future__ import annotations

import math

_TIE_S = 1e-9  # a cycle a period after the last state, to rounding, is due (50 Hz cycles, 10 Hz states)


class StateSchedule:
    """Decides, cycle by cycle, whether the state message goes out (see the module docstring)."""

    def __init__(self, rate_hz: float) -> None:
        if not rate_hz > 0.0:
            raise ValueError(f"the state rate must be > 0 Hz, got {rate_hz}")
        self.period = 1.0 / rate_hz
        self._last_sent: float | None = None
        self._last_state: str | None = None

    def due(self, now: float, safety_state: str) -> bool:
        """Whether to publish this cycle's state at monotonic time ``now`` [s]; if so it counts
        as sent. A cycle later than the period by a fraction of a cycle still keeps the rate:
        the next one is due a period after this one was due, not after it went out."""
        since = math.inf if self._last_sent is None else now - self._last_sent
        if safety_state == self._last_state and since < self.period - _TIE_S:
            return False
        if self._last_sent is None or safety_state != self._last_state or since >= 2.0 * self.period:
            self._last_sent = now
        else:
            self._last_sent += self.period  # the slot it was due in
        self._last_state = safety_state
        return True
