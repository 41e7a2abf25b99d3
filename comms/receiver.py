"""Receiving validated messages: decode, filter, order, count every drop, never raise.

A :class:`Receiver` subscribes to one key expression and keeps, per sender, the newest message
of one type for one fleet. It drops (and counts, by reason) payloads larger than the schema
allows (checked on the length, before any copy), payloads that do not decode, messages of another
type or fleet, senders outside ``senders``, duplicates and out-of-order sequence numbers; drops
are logged at most once per reason per ``log_period`` seconds, with the count. Nothing raises
into the caller: the control loop just asks for ``latest()``.

Order is kept per sender *and incarnation*: a sender that restarts (a new random incarnation,
its seq from 1 again) is followed at once. Which incarnation of a sender is the real one is the
consumer's decision (a follower switches to a restarted leader only for a plan that passes its
checks, and then never takes the old one again: :mod:`robot_agent.formation.reference`), so that one
forged message with a new incarnation cannot cut a robot off its leader. Messages for which
``unordered`` is true (an emergency stop) skip the order and duplicate checks.

A receiver handles each sample on Zenoh's thread as it arrives (a Python callback, the GIL taken
for each), or, with ``queued``, lets samples wait in Zenoh's own ring of the newest ``queued``
(no Python runs for them on arrival; the oldest are dropped when the ring is full) until the
consumer's thread takes them all at once (:meth:`Receiver.take`). The control loop takes the
states and plans it hears every cycle that way: a robot hears the states of every other robot
of its fleet, and handled back to back on the loop's thread they cost a fraction of as many
callbacks, each on a thread woken for it. A message taken is known to have arrived after the previous
take and no later than this one: :meth:`Receiver.take` records it as heard at the earlier of
the two, so that a silence is never shorter than it was.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable, Collection
from typing import Generic, TypeVar

import zenoh

from comms.messages import InvalidMessage, Message, OversizedMessage, decode, decode_received

M = TypeVar("M", bound=Message)  # the one message class a Receiver accepts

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


class Receiver(Generic[M]):
    """Newest valid messages of ``kind`` for ``fleet`` on ``key`` (see the module docstring).

    Args:
        session: the Zenoh session.
        key: key expression to subscribe to (may contain wildcards).
        kind: the message class accepted (e.g. :class:`comms.messages.LeaderPlan`).
        fleet: messages of other fleets are dropped.
        on_message: called with each message that passed these checks, from Zenoh's thread
            (with ``queued``, the taker's); a ``str`` it returns refuses the message (the
            reason): it is counted as dropped and does not count for its sender's order, so a
            refused seq cannot hide later messages.
        clock: a callable giving the receive time recorded with each message.
        senders: the sender ids accepted (None: any).
        unordered: messages for which this is true skip the order and duplicate checks.
        incarnations: how many incarnations per sender keep their own order (the oldest is
            forgotten beyond that).
        queued: samples wait in a ring of the newest ``queued`` until :meth:`take` (None: each
            is handled on arrival, on Zenoh's thread); ``on_message`` then runs in the taker's thread.
    """

    def __init__(
        self,
        session,
        key: str,
        kind: type[M],
        fleet: str,
        on_message: Callable[[M], object] | None = None,
        clock: Callable[[], float] = time.monotonic,
        log_period: float = 5.0,
        senders: Collection[int] | None = None,
        unordered: Callable[[M], bool] | None = None,
        incarnations: int = 8,
        queued: int | None = None,
    ) -> None:
        if queued is not None and queued < 1:
            raise ValueError(f"queued: at least 1 sample, got {queued}")
        self.kind, self.fleet, self.on_message, self.clock = kind, fleet, on_message, clock
        self.allowed = None if senders is None else frozenset(senders)
        self.unordered = unordered
        self.restarts = 0
        self._last_seq: dict[int, dict[int, int]] = {}  # sender -> incarnation -> newest seq
        self._incarnations = incarnations
        self.drops: Counter[str] = Counter()
        self.accepted = 0
        self._lock = threading.Lock()
        self._newest: dict[int, tuple[M, float]] = {}
        self._log = RateLimitedLog(log, log_period)
        self.queued = queued
        self._taken_at: float | None = None  # the clock at the last take
        if session is None:
            self._subscriber = None
        elif queued is None:
            self._subscriber = session.declare_subscriber(key, self._on_sample)
        else:
            self._subscriber = session.declare_subscriber(key, zenoh.handlers.RingChannel(queued))

    def _drop(self, reason: str, detail: str) -> None:
        with self._lock:
            self.drops[reason] += 1
        self._log.event(f"dropped message ({reason})", detail)

    def take(self) -> list[M]:
        """A ``queued`` receiver: every sample waiting, handled now in order, in this thread; the
        messages accepted (each recorded as heard at the previous take, the earliest it can have
        come, or now at the first). Nothing for a receiver that handles samples on arrival."""
        if self.queued is None or self._subscriber is None:
            return []
        now = self.clock()
        since = now if self._taken_at is None else self._taken_at
        self._taken_at = now
        accepted = []
        while (sample := self._subscriber.try_recv()) is not None:
            message = self._on_sample(sample, since)
            if message is not None:
                accepted.append(message)
        return accepted

    def _on_sample(self, sample, received: float | None = None) -> M | None:
        try:
            message = decode_received(sample.payload)
        except OversizedMessage as exc:
            self._drop("oversized", str(exc))
            return None
        except InvalidMessage as exc:
            self._drop("invalid", str(exc))
            return None
        except Exception as exc:  # a payload that cannot even be read
            self._drop("unreadable", str(exc))
            return None
        return self._accept(message, received)

    def handle(self, payload: bytes) -> M | None:
        """Process one payload as if it arrived; returns the message if accepted."""
        try:
            message = decode(payload)
        except InvalidMessage as exc:
            self._drop("invalid", str(exc))
            return None
        return self._accept(message)

    def _accept(self, message: object, received: float | None = None) -> M | None:
        if not isinstance(message, self.kind):
            self._drop("wrong type", type(message).__name__)
            return None
        if message.fleet != self.fleet:
            self._drop("other fleet", message.fleet)
            return None
        if self.allowed is not None and message.sender not in self.allowed:
            self._drop("sender not allowed", f"sender {message.sender} on {self.kind.__name__}")
            return None
        received = self.clock() if received is None else received
        ordered = self.unordered is None or not self.unordered(message)
        with self._lock:
            reason = self._order(message) if ordered else None
        if reason == "duplicate":  # a repeat sent on purpose (commands go out three times): no log
            with self._lock:
                self.drops[reason] += 1
            return None
        if reason is not None:
            self._drop(reason, f"sender {message.sender} seq {message.seq}")
            return None
        if self.on_message is not None:
            try:
                refusal = self.on_message(message)
            except Exception:  # the consumer's bug must not kill Zenoh's thread, or the taker
                log.exception("message handler failed")
                refusal = None
            if isinstance(refusal, str):  # refused: it counts for nothing, the sender's order included
                self._drop("refused by its consumer", refusal)
                return None
        with self._lock:
            if ordered and self._order(message, record=True) is not None:
                return None  # a newer one was taken meanwhile
            self._newest[message.sender] = (message, received)
            self.accepted += 1
        return message

    def _order(self, message: M, record: bool = False) -> str | None:
        """Why ``message`` is out of order for its sender and incarnation (None: in order; with
        ``record``, it is then the newest of them). Called with the lock held."""
        seqs = self._last_seq.setdefault(message.sender, {})
        last = seqs.get(message.incarnation)
        if last is None:
            if record:
                if seqs:
                    self.restarts += 1
                    log.info("sender %d: a new incarnation (restarted?)", message.sender)
                if len(seqs) >= self._incarnations:
                    del seqs[next(iter(seqs))]  # the oldest heard
                seqs[message.incarnation] = message.seq
            return None
        if message.seq == last:
            return "duplicate"
        if message.seq < last:
            return "out of order"
        if record:
            seqs[message.incarnation] = message.seq
        return None

    def latest(self, sender: int | None = None) -> tuple[M, float] | None:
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
