"""A simulated lossy, slow network link in front of a message consumer (for ``--sim`` runs).

Real Zenoh on loopback loses nothing and delivers in a fraction of a millisecond; to see how the
formation copes with a bad radio link, a follower can put its leader-plan input behind an
``ImpairedLink``: each message is dropped with probability ``loss``, and the others are handed to
the consumer ``latency`` seconds after they arrived, by the control loop's ``deliver()`` call at
the start of each cycle (so the delay is ``latency`` plus up to one cycle). Plans carry their
fleet-time stamp, so the consumer sees their true age.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Generic, TypeVar

import numpy as np

Message = TypeVar("Message")


class ImpairedLink(Generic[Message]):
    """Drops messages with probability ``loss`` and delays the rest by ``latency`` [s].

    ``offer`` may be called from any thread (the Zenoh callback); ``deliver`` from the consumer's
    thread, which is where ``consumer`` runs.
    """

    def __init__(self, consumer: Callable[[Message], object], loss: float, latency: float, seed: int = 0) -> None:
        if not 0.0 <= loss < 1.0:
            raise ValueError(f"loss must be in [0, 1), got {loss}")
        if not latency >= 0.0:
            raise ValueError(f"latency must be >= 0 s, got {latency}")
        self._consumer, self.loss, self.latency = consumer, loss, latency
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()
        self._queue: deque[tuple[float, Message]] = deque()
        self.offered = 0
        self.dropped = 0

    def offer(self, message: Message) -> None:
        with self._lock:
            self.offered += 1
            if self._rng.random() < self.loss:
                self.dropped += 1
                return
            self._queue.append((time.monotonic() + self.latency, message))

    def deliver(self, now: float | None = None) -> int:
        """Hand every message that is due (by the monotonic clock, or ``now``) to the consumer."""
        now = time.monotonic() if now is None else now
        due = []
        with self._lock:
            while self._queue and self._queue[0][0] <= now:
                due.append(self._queue.popleft()[1])
        for message in due:
            self._consumer(message)
        return len(due)
