"""Receiving validated messages: decode, filter, order, count every drop, never raise.

A :class:`Receiver` subscribes to one key expression and keeps, per sender, the newest message
of one type for one fleet. It drops (and counts, by reason) payloads that do not decode,
messages of another type or fleet, duplicates and out-of-order sequence numbers; drops are
logged at most once per reason per ``log_period`` seconds, with the count. Nothing raises into
the caller: the control loop just asks for ``latest()``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable

from comms.messages import InvalidMessage, decode

log = logging.getLogger(__name__)


class RateLimitedLog:
    """Logs an event kind at most once per ``period`` seconds, with how many happened since."""

    def __init__(self, logger: logging.Logger, period: float = 5.0) -> None:
        self.logger, self.period = logger, period
        self._last: dict[str, float] = {}
        self._pending: Counter[str] = Counter()

    def event(self, kind: str, detail: str) -> None:
        now = time.monotonic()
        self._pending[kind] += 1
        if now - self._last.get(kind, -1e9) >= self.period:
            self.logger.warning("%s (%d since the last report): %s", kind, self._pending[kind], detail)
            self._last[kind] = now
            self._pending[kind] = 0


class Receiver:
    """Newest valid messages of ``kind`` for ``fleet`` on ``key`` (see the module docstring).

    Args:
        session: the Zenoh session.
        key: key expression to subscribe to (may contain wildcards).
        kind: the message class accepted (e.g. :class:`comms.messages.LeaderPlan`).
        fleet: messages of other fleets are dropped.
        on_message: called with each accepted message, from the network thread.
        clock: a callable giving the receive time recorded with each message.
    """

    def __init__(
        self,
        session,
        key: str,
        kind: type,
        fleet: str,
        on_message: Callable | None = None,
        clock: Callable[[], float] = time.monotonic,
        log_period: float = 5.0,
    ) -> None:
        self.kind, self.fleet, self.on_message, self.clock = kind, fleet, on_message, clock
        self.drops: Counter[str] = Counter()
        self.accepted = 0
        self._lock = threading.Lock()
        self._newest: dict[int, tuple[object, float]] = {}
        self._log = RateLimitedLog(log, log_period)
        self._subscriber = session.declare_subscriber(key, self._on_sample) if session is not None else None

    def _drop(self, reason: str, detail: str) -> None:
        with self._lock:
            self.drops[reason] += 1
        self._log.event(f"dropped message ({reason})", detail)

    def _on_sample(self, sample) -> None:
        try:
            payload = sample.payload.to_bytes()
        except Exception as exc:  # a payload that cannot even be read
            self._drop("unreadable", str(exc))
            return
        self.handle(payload)

    def handle(self, payload: bytes) -> object | None:
        """Process one payload as if it arrived; returns the message if accepted."""
        try:
            message = decode(payload)
        except InvalidMessage as exc:
            self._drop("invalid", str(exc))
            return None
        if not isinstance(message, self.kind):
            self._drop("wrong type", type(message).__name__)
            return None
        if message.fleet != self.fleet:
            self._drop("other fleet", message.fleet)
            return None
        received = self.clock()
        with self._lock:
            previous = self._newest.get(message.sender)
            if previous is not None:
                if message.seq == previous[0].seq:
                    self.drops["duplicate"] += 1
                    return None
                if message.seq < previous[0].seq:
                    self.drops["out of order"] += 1
                    return None
            self._newest[message.sender] = (message, received)
            self.accepted += 1
        if self.on_message is not None:
            try:
                self.on_message(message)
            except Exception:  # the consumer's bug must not kill the network thread
                log.exception("message handler failed")
        return message

    def latest(self, sender: int | None = None) -> tuple[object, float] | None:
        """(message, receive time) of the newest message (of ``sender``, or of anyone)."""
        with self._lock:
            if sender is not None:
                return self._newest.get(sender)
            if not self._newest:
                return None
            return max(self._newest.values(), key=lambda item: item[1])

    def senders(self) -> list[int]:
        """The ids of every sender heard from so far, sorted."""
        with self._lock:
            return sorted(self._newest)

    def close(self) -> None:
        if self._subscriber is not None:
            self._subscriber.undeclare()
