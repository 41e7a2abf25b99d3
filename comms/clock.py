"""The fleet clock: one time base for everything that crosses processes (paper, section IV:
"the internal clock of each agent has to be synchronized").

Fleet time = local monotonic clock + an estimated offset (and drift). The time master (the
leader by default) answers clock queries on ``omni/<fleet>/clock``; every follower runs
NTP-style four-timestamp exchanges: t1 (client send, local), t2 (master receive, fleet), t3
(master send, fleet), t4 (client receive, local) give

    offset θ = ((t2 - t1) + (t3 - t4)) / 2,   round trip δ = (t4 - t1) - (t3 - t2).

The error of θ is at most δ / 2, so only the exchanges with the smallest round trips are kept;
offset and drift are the least-squares line through them over local time. Synchronization
blocks at start until enough exchanges succeeded (or fails with a clear error), and runs again
periodically.

For simulation, :class:`SkewedClock` gives a process a local clock with an injected offset and
drift, so the synchronization is really exercised.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from comms import topics
from comms.messages import SCHEMA_VERSION, ClockReply, ClockRequest, InvalidMessage, decode, encode

log = logging.getLogger(__name__)


class ClockSyncError(RuntimeError):
    """The fleet clock could not be synchronized (no time master answered)."""


class MonotonicClock:
    """The local clock: ``time.monotonic()`` [s]."""

    def now(self) -> float:
        return time.monotonic()


@dataclass
class SkewedClock:
    """A local clock that is ``offset`` [s] off and runs ``drift`` (e.g. 100e-6) fast."""

    offset: float = 0.0
    drift: float = 0.0

    def __post_init__(self) -> None:
        self._origin = time.monotonic()

    def now(self) -> float:
        elapsed = time.monotonic() - self._origin
        return self._origin + self.offset + elapsed * (1.0 + self.drift)


@dataclass(frozen=True)
class ClockSample:
    """One exchange: local time of the sample, offset estimate and round trip [s]."""

    local: float
    offset: float
    round_trip: float


class FleetClock:
    """Fleet time from a local clock and the current offset/drift estimate.

    The time master's fleet clock is its local clock (offset 0). A follower's estimate comes
    from :class:`ClockSynchronizer`.
    """

    def __init__(self, local=None) -> None:
        self.local = local or MonotonicClock()
        self._lock = threading.Lock()
        self._offset = 0.0
        self._drift = 0.0
        self._reference = 0.0
        self.synchronized = False

    def set_estimate(self, offset: float, drift: float, reference: float) -> None:
        """Fleet time = local + offset + drift · (local - reference)."""
        with self._lock:
            self._offset, self._drift, self._reference = offset, drift, reference
            self.synchronized = True

    def offset(self, local: float | None = None) -> float:
        """The offset fleet - local at local time ``local`` (now by default) [s]."""
        local = self.local.now() if local is None else local
        with self._lock:
            return self._offset + self._drift * (local - self._reference)

    def time(self) -> float:
        """Fleet time now [s]."""
        local = self.local.now()
        return local + self.offset(local)


class ClockServer:
    """The time master: answers clock queries with its fleet time."""

    def __init__(self, session, fleet: str, robot_id: int, clock: FleetClock) -> None:
        self.fleet, self.robot_id, self.clock = fleet, robot_id, clock
        self.answered = 0
        self.rejected = 0
        self._queryable = session.declare_queryable(topics.clock(fleet), self._on_query)

    def _on_query(self, query) -> None:
        t2 = self.clock.time()
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            request = decode(payload)
            if not isinstance(request, ClockRequest) or request.fleet != self.fleet:
                raise InvalidMessage("not a clock request of this fleet")
        except InvalidMessage as exc:
            self.rejected += 1
            log.debug("clock query rejected: %s", exc)
            return
        reply = ClockReply(SCHEMA_VERSION, self.fleet, self.robot_id, request.seq, request.t1, t2, self.clock.time())
        query.reply(topics.clock(self.fleet), encode(reply))
        self.answered += 1

    def close(self) -> None:
        self._queryable.undeclare()


class ClockSynchronizer:
    """A follower's side: exchanges with the master and the offset/drift estimate.

    Args:
        session: the Zenoh session.
        fleet, robot_id: who asks.
        clock: the FleetClock to keep synchronized.
        window: how many recent exchanges the estimate considers.
        best: how many of them (smallest round trips) define it.
    """

    def __init__(self, session, fleet: str, robot_id: int, clock: FleetClock, window: int = 64, best: int = 16) -> None:
        self.session, self.fleet, self.robot_id, self.clock = session, fleet, robot_id, clock
        self.samples: deque[ClockSample] = deque(maxlen=window)
        self.best = best
        self._seq = 0
        self.failures = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def exchange(self, timeout: float = 0.5) -> ClockSample | None:
        """One four-timestamp exchange; None when the master does not answer in time."""
        self._seq += 1
        t1 = self.clock.local.now()
        request = ClockRequest(SCHEMA_VERSION, self.fleet, self.robot_id, self._seq, t1)
        try:
            replies = self.session.get(topics.clock(self.fleet), payload=encode(request), timeout=timeout)
            for reply in replies:
                t4 = self.clock.local.now()
                if reply.ok is None:
                    continue
                try:
                    answer = decode(reply.ok.payload.to_bytes())
                except InvalidMessage:
                    continue
                if not isinstance(answer, ClockReply) or answer.seq != self._seq or answer.t1 != t1:
                    continue
                sample = ClockSample(
                    local=(t1 + t4) / 2.0,
                    offset=((answer.t2 - t1) + (answer.t3 - t4)) / 2.0,
                    round_trip=(t4 - t1) - (answer.t3 - answer.t2),
                )
                self.samples.append(sample)
                return sample
        except Exception as exc:  # a closed session or a network error: this exchange failed
            log.debug("clock exchange failed: %s", exc)
        self.failures += 1
        return None

    def estimate(self) -> tuple[float, float, float] | None:
        """(offset at reference, drift, reference local time) from the best recent exchanges."""
        if not self.samples:
            return None
        chosen = sorted(self.samples, key=lambda sample: sample.round_trip)[: self.best]
        local = np.array([sample.local for sample in chosen])
        offset = np.array([sample.offset for sample in chosen])
        reference = float(np.mean(local))
        spread = float(np.ptp(local))
        if len(chosen) >= 4 and spread > 1.0:  # drift is only observable over some time
            drift, intercept = np.polyfit(local - reference, offset, 1)
            return float(intercept), float(drift), reference
        return float(np.median(offset)), 0.0, reference

    def synchronize(self, exchanges: int = 16, timeout: float = 5.0) -> None:
        """Block until ``exchanges`` succeeded (at least 1) or raise :class:`ClockSyncError`."""
        deadline = time.monotonic() + timeout
        done = 0
        while done < exchanges and time.monotonic() < deadline:
            if self.exchange(timeout=min(0.5, max(0.05, deadline - time.monotonic()))) is not None:
                done += 1
        if done == 0:
            raise ClockSyncError(
                f"fleet clock: no answer from the time master on {topics.clock(self.fleet)} within {timeout:g} s"
            )
        self._apply()

    def _apply(self) -> None:
        estimate = self.estimate()
        if estimate is not None:
            self.clock.set_estimate(*estimate)

    def start(self, period: float = 1.0, exchanges: int = 4) -> None:
        """Keep synchronizing in the background: ``exchanges`` every ``period`` seconds."""

        def run() -> None:
            while not self._stop.wait(period):
                for _ in range(exchanges):
                    self.exchange()
                self._apply()

        self._thread = threading.Thread(target=run, name="clock-sync", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
