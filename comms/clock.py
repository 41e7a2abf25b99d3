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

A reply is used only when it comes from the configured time master (its sender id), for this
fleet, answers this request (seq and t1), and has a round trip in [0, ``max_round_trip``]
(50 ms by default); anything else is counted in ``rejected`` by reason. Once synchronized, a
sample whose offset differs from the estimate by more than ``max_jump`` (50 ms) is taken only
when ``jump_samples`` such samples come in a row and agree with each other: one lying or
delayed answer cannot move the clock. A time master that restarts (a new incarnation in its
replies, and no answer from the old one, ``jump_samples`` exchanges in a row) may have a new time
base: the clock is marked unsynchronized (followers hold) and synchronizes again from scratch.

Many small steps are a jump too. Two oscillators drift apart by ±100 ppm each, so an estimate
is taken only while (a) its fitted drift is within ``max_drift`` (500 ppm by default) beyond
what the exchanges' round trips can explain, and (b) the offset it gives has moved from the
*anchor* (the offset of the first estimate after a synchronization from scratch) by at most
``max_jump + max_drift · elapsed``: fleet time is checked against the local monotonic clock.
An estimate outside those bounds is not applied, and the clock is marked unsynchronized (the
robot holds) until the estimates come back within them; only a master restart sets a new
anchor. A sustained jump (above) is therefore held too: the master's fleet clock is its local
monotonic clock, which does not jump while the same incarnation runs, so a jump of its answers
is a fault of the master or of the network, not a new time base. A master that walks its
answers by 20 ms a second in steps under ``max_jump`` is held within a few seconds.

The error promised while synchronized: against an honest master, at most half the round trip
of the exchanges used (``max_round_trip / 2``, 25 ms; about 0.1 ms on a quiet LAN) plus
``max_drift`` times the time since the estimate was made; against any master, the clock never
moves further than the bound (b) from its anchor.

For simulation, :class:`SkewedClock` gives a process a local clock with an injected offset and
drift, so the synchronization is really exercised.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass

import numpy as np
import zenoh

from comms import topics
from comms.messages import SCHEMA_VERSION, ClockReply, ClockRequest, InvalidMessage, decode_received, encode
from comms.publisher import Identity

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ClockLimits:
    """What a :class:`ClockSynchronizer` accepts from the time master.

    Attributes:
        max_round_trip: the longest round trip used [s].
        max_jump: the largest offset change taken from one sample once synchronized [s].
        max_drift: the largest rate between the master's clock and the local one [s/s] (the
            two oscillators' tolerances together, with margin).
    """

    max_round_trip: float = 0.05
    max_jump: float = 0.05
    max_drift: float = 500e-6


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

    def step(self, seconds: float) -> None:
        """The clock jumps by ``seconds`` (a simulated fault: real monotonic clocks do not)."""
        self.offset += seconds


@dataclass(frozen=True)
class ClockSample:
    """One exchange: local time of the sample, offset estimate and round trip [s]."""

    local: float
    offset: float
    round_trip: float


SETTLE_S = 2.0  # a clock held for its bounds is judged again over exchanges spanning this long [s]


@dataclass(frozen=True)
class _Fit:
    """The offset line through the best recent exchanges: ``offset`` [s] at local time
    ``reference`` [s], ``drift`` [s/s]; ``unsure``: the drift the exchanges' round trips cannot
    tell from zero [s/s]; ``newest`` the local time of the newest exchange used and ``spread``
    the local time they span [s]."""

    offset: float
    drift: float
    reference: float
    unsure: float
    newest: float
    spread: float

    def offset_at(self, local: float) -> float:
        return self.offset + self.drift * (local - self.reference)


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

    def invalidate(self) -> None:
        """The estimate no longer holds (the time master restarted): unsynchronized until the next."""
        with self._lock:
            self.synchronized = False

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

    def __init__(self, session, identity: Identity, clock: FleetClock) -> None:
        self.identity, self.fleet, self.clock = identity, identity.fleet, clock
        self.answered = 0
        self.rejected = 0
        self._queryable = session.declare_queryable(topics.clock(self.fleet), self._on_query)

    def _on_query(self, query) -> None:
        t2 = self.clock.time()
        try:
            if query.payload is None:
                raise InvalidMessage("a clock query without a payload")
            request = decode_received(query.payload)
            if not isinstance(request, ClockRequest) or request.fleet != self.fleet:
                raise InvalidMessage("not a clock request of this fleet")
        except InvalidMessage as exc:
            self.rejected += 1
            log.debug("clock query rejected: %s", exc)
            return
        me = self.identity
        reply = ClockReply(
            version=SCHEMA_VERSION, fleet=me.fleet, sender=me.sender, incarnation=me.incarnation,
            seq=request.seq, t1=request.t1, t2=t2, t3=self.clock.time(),
        )  # fmt: skip
        query.reply(topics.clock(self.fleet), encode(reply))
        self.answered += 1

    def close(self) -> None:
        self._queryable.undeclare()


class ClockSynchronizer:
    """A follower's side: exchanges with the master and the offset/drift estimate.

    Args:
        session: the Zenoh session.
        identity: who asks (fleet, id, incarnation).
        clock: the FleetClock to keep synchronized.
        master: the time master's robot id (the fleet's leader).
        limits: the round trip, jump and drift it accepts.
        jump_samples: how many agreeing samples in a row make a larger change real.
        window: how many recent exchanges the estimate considers.
        best: how many of them (smallest round trips) define it.
    """

    def __init__(
        self,
        session,
        identity: Identity,
        clock: FleetClock,
        master: int = 0,
        limits: ClockLimits = ClockLimits(),
        jump_samples: int = 4,
        window: int = 64,
        best: int = 16,
    ) -> None:
        self.session, self.identity, self.fleet, self.clock = session, identity, identity.fleet, clock
        self.master, self.jump_samples = master, jump_samples
        self.max_round_trip, self.max_jump, self.max_drift = limits.max_round_trip, limits.max_jump, limits.max_drift
        self.samples: deque[ClockSample] = deque(maxlen=window)
        self.best = best
        self.out_of_bounds = 0  # estimates refused for their drift or their walk from the anchor
        self._anchor: tuple[float, float] | None = None  # (local, offset) of the first estimate
        self._bounds_problem: str | None = None  # why the clock is held, while it is
        self._seq = 0
        self.failures = 0
        self.rejected: Counter[str] = Counter()
        self.master_incarnation: int | None = None
        self.master_restarts = 0
        self._pending: list[ClockSample] = []  # samples of a jump not yet sustained
        self._newcomer: tuple[int | None, int] = (None, 0)  # another master incarnation, exchanges in a row
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def exchange(self, timeout: float = 0.5) -> ClockSample | None:
        """One four-timestamp exchange; None when no acceptable answer came in time.

        Zenoh's default query target is used (asking every queryable at every exchange made three
        agents on two cores overrun 30 times as often). What would change the clock a lot (a jump
        sustained over ``jump_samples`` exchanges, a new master incarnation answering alone that
        often) is checked once more by asking *every* queryable: it is taken only if no answer of
        the current master contradicts it, so a liar that Zenoh happens to prefer cannot move the
        clock or make it resynchronize."""
        answers = self._ask(timeout, every=False)
        if answers is None:
            self.failures += 1
            return None
        others: list[tuple[int, ClockSample]] = []
        for incarnation, sample in answers:
            if self.master_incarnation is None or incarnation == self.master_incarnation:
                self._newcomer = (None, 0)
                if self.master_incarnation is None:
                    self.master_incarnation = incarnation
                if self._take(sample):
                    return sample
            else:
                others.append((incarnation, sample))
        if others:
            return self._newcomer_answer(*others[0])
        self.failures += 1
        return None

    def _ask(self, timeout: float, every: bool) -> list[tuple[int, ClockSample]] | None:
        """The acceptable answers (master incarnation, sample) to one query, as they came within
        the longest usable round trip; None when the query itself failed."""
        me = self.identity
        with self._lock:
            self._seq += 1
            seq = self._seq
        t1 = self.clock.local.now()
        request = ClockRequest(
            version=SCHEMA_VERSION, fleet=me.fleet, sender=me.sender, incarnation=me.incarnation, seq=seq, t1=t1
        )
        arrived: queue.SimpleQueue = queue.SimpleQueue()
        options = {"target": zenoh.QueryTarget.ALL, "consolidation": zenoh.ConsolidationMode.NONE} if every else {}
        try:
            self.session.get(
                topics.clock(self.fleet),
                lambda reply: arrived.put((reply, self.clock.local.now())),
                payload=encode(request),
                timeout=timeout,
                **options,
            )
        except Exception as exc:  # a closed session or a network error: this exchange failed
            log.debug("clock exchange failed: %s", exc)
            return None
        answers = []
        deadline = time.monotonic() + min(timeout, 1.5 * self.max_round_trip + 0.01)
        while (remaining := deadline - time.monotonic()) > 0.0:
            try:
                reply, t4 = arrived.get(timeout=remaining)
            except queue.Empty:
                break
            if reply.ok is not None and (answer := self._answer(reply.ok.payload, seq, t1, t4)) is not None:
                answers.append(answer)
                if not every:
                    break  # the one Zenoh chose
        return answers

    def _confirmed(self, check) -> bool:
        """Ask every queryable; ``check(answers)`` decides whether they confirm a change."""
        answers = self._ask(0.5, every=True)
        return bool(answers) and check(answers)

    def _newcomer_answer(self, incarnation: int, sample: ClockSample) -> ClockSample | None:
        """Only another incarnation answered: the master restarted, once that happened often
        enough and no answer of the old incarnation contradicts it."""
        previous, count = self._newcomer
        count = count + 1 if previous == incarnation else 1
        self._newcomer = (incarnation, count)
        if count < self.jump_samples:
            self._reject("another master incarnation (not yet sustained)")
            self.failures += 1
            return None
        self._newcomer = (None, 0)
        old = self.master_incarnation
        if not self._confirmed(lambda answers: all(inc != old for inc, _ in answers)):
            self._reject("another master incarnation, but the current one still answers")
            self.failures += 1
            return None
        self.master_restarts += 1
        log.warning("fleet clock: the time master restarted (a new incarnation): synchronizing again")
        self.clock.invalidate()
        with self._lock:
            self.master_incarnation = incarnation
            self.samples.clear()
            self._pending.clear()
            self.samples.append(sample)
            self._anchor = None  # a new time base
        return sample

    def _reject(self, reason: str) -> None:
        self.rejected[reason] += 1
        log.debug("clock reply rejected: %s", reason)

    def _answer(self, payload, seq: int, t1: float, t4: float) -> tuple[int, ClockSample] | None:
        """(master incarnation, sample) of one reply, or None (counted) when it is not the
        master's answer to this request."""
        try:
            answer = decode_received(payload)
        except InvalidMessage:
            self._reject("invalid")
            return None
        if not isinstance(answer, ClockReply) or answer.fleet != self.fleet:
            self._reject("not a clock reply of this fleet")
            return None
        if answer.sender != self.master:
            self._reject("not from the time master")
            return None
        if answer.seq != seq or answer.t1 != t1:
            self._reject("answers another request")
            return None
        round_trip = (t4 - t1) - (answer.t3 - answer.t2)
        if not 0.0 <= round_trip <= self.max_round_trip:
            self._reject("round trip outside [0, max]")
            return None
        offset = ((answer.t2 - t1) + (answer.t3 - t4)) / 2.0
        return answer.incarnation, ClockSample(local=(t1 + t4) / 2.0, offset=offset, round_trip=round_trip)

    def _take(self, sample: ClockSample) -> bool:
        """Add ``sample`` unless it would jump a synchronized clock without support (see the class)."""
        with self._lock:
            if not self.clock.synchronized or not self.samples:
                self.samples.append(sample)
                return True
            jump = sample.offset - self.clock.offset(sample.local)
            if abs(jump) <= self.max_jump:
                self._pending.clear()
                self.samples.append(sample)
                return True
            if self._pending and abs(sample.offset - self._pending[-1].offset) > self.max_jump:
                self._pending.clear()
            self._pending.append(sample)
            if len(self._pending) < self.jump_samples:
                self.rejected["unsustained jump"] += 1
                return False
        wanted, current = sample.offset, self.master_incarnation

        def agree(answers) -> bool:  # every answer of the current master shows the jump too
            offsets = [other.offset for inc, other in answers if inc == current]
            return bool(offsets) and all(abs(offset - wanted) <= self.max_jump for offset in offsets)

        confirmed = self._confirmed(agree)
        with self._lock:
            if not confirmed:
                self._pending.clear()
                self.rejected["jump contradicted by the master"] += 1
                return False
            log.warning(
                "fleet clock: offset jumps by %+.1f ms (sustained over %d exchanges)", jump * 1e3, len(self._pending)
            )
            self.samples.clear()
            self.samples.extend(self._pending)
            self._pending.clear()
            self.clock.invalidate()  # re-estimated from the new samples by _apply, held by its anchor
            return True

    def estimate(self) -> tuple[float, float, float] | None:
        """(offset at reference, drift, reference local time) from the best recent exchanges."""
        fit = self._fit()
        return None if fit is None else (fit.offset, fit.drift, fit.reference)

    def _fit(self) -> _Fit | None:
        """The line through the best recent exchanges (see :class:`_Fit`)."""
        with self._lock:
            samples = list(self.samples)
        if not samples:
            return None
        chosen = sorted(samples, key=lambda sample: sample.round_trip)[: self.best]
        local = np.array([sample.local for sample in chosen])
        offset = np.array([sample.offset for sample in chosen])
        reference = float(np.mean(local))
        spread = float(np.ptp(local))
        newest = float(np.max(local))
        if len(chosen) >= 4 and spread > 1.0:  # drift is only observable over some time
            drift, intercept = np.polyfit(local - reference, offset, 1)
            # Each offset is off by at most half its round trip: two of them, ``spread`` apart.
            unsure = max(sample.round_trip for sample in chosen) / spread
            return _Fit(float(intercept), float(drift), reference, unsure, newest, spread)
        return _Fit(float(np.median(offset)), 0.0, reference, 0.0, newest, spread)

    def _out_of_bounds(self, fit: _Fit) -> str | None:
        """Why this estimate leaves the bounds of the module docstring, or None."""
        if abs(fit.drift) > self.max_drift + fit.unsure:
            return (
                f"the time master's clock runs {fit.drift * 1e6:+.0f} ppm against this one "
                f"(bound {self.max_drift * 1e6:.0f})"
            )
        if self._bounds_problem is not None and fit.spread < SETTLE_S:
            return self._bounds_problem  # not yet seen long enough to tell its drift
        if self._anchor is None:
            return None
        anchor_local, anchor_offset = self._anchor
        moved = fit.offset_at(fit.newest) - anchor_offset
        elapsed = max(0.0, fit.newest - anchor_local)
        bound = self.max_jump + self.max_drift * elapsed
        if abs(moved) > bound:
            return (
                f"the time master's answers moved {moved * 1e3:+.1f} ms in {elapsed:.1f} s (bound {bound * 1e3:.1f} ms)"
            )
        return None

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
        """Apply the current estimate if it is within bounds; else hold the clock unsynchronized."""
        fit = self._fit()
        if fit is None:
            return
        problem = self._out_of_bounds(fit)
        if problem is not None:
            self.out_of_bounds += 1
            if self._bounds_problem is None:
                log.warning(
                    "fleet clock: %s: unsynchronized, the robot holds until the answers come back within bounds "
                    "or the time master restarts",
                    problem,
                )
            self._bounds_problem = problem
            self.clock.invalidate()
            return
        if self._bounds_problem is not None:
            log.warning("fleet clock: the time master's answers are within bounds again")
            self._bounds_problem = None
        drift = min(max(fit.drift, -self.max_drift), self.max_drift)  # within what the round trips explain
        if self._anchor is None:
            self._anchor = (fit.newest, fit.offset_at(fit.newest))
        self.clock.set_estimate(fit.offset, drift, fit.reference)

    def start(self, period: float = 0.5, exchanges: int = 4, first: float | None = None) -> None:
        """Keep synchronizing in the background: ``exchanges`` every ``period`` seconds, and a
        burst of them while the clock is not synchronized (not yet, or the master restarted);
        the first round after ``first`` seconds (default: one period)."""

        def run() -> None:
            wait = period if first is None else first
            while not self._stop.wait(wait):
                wait = period
                burst = 1 if self.clock.synchronized else 4
                for _ in range(exchanges * burst):
                    self.exchange()
                self._apply()

        self._thread = threading.Thread(target=run, name="clock-sync", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
