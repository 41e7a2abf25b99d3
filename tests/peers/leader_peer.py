"""A stand-in leader in its own process: fleet clock master (skewed) and a plan publisher.

    python tests/peers/leader_peer.py PORT DURATION CLOCK_OFFSET

Listens on tcp/127.0.0.1:PORT (multicast off), answers clock queries with its own (skewed)
clock and publishes a LeaderPlan every 50 ms whose s grows at 0.4 m/s of its fleet time.
Prints READY when listening and exits after DURATION seconds.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from comms import topics
from comms.clock import ClockServer, FleetClock, SkewedClock
from comms.messages import SCHEMA_VERSION, LeaderPlan, encode
from comms.session import SessionSettings, open_session

START = 1000.0  # fleet time at which s = 0


def main() -> int:
    port, duration, offset = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
    session = open_session(SessionSettings(listen=(f"tcp/127.0.0.1:{port}",)))
    clock = FleetClock(SkewedClock(offset=offset, drift=100e-6))
    server = ClockServer(session, "lab", 0, clock)
    publisher = session.declare_publisher(topics.leader_plan("lab"))
    print("READY", flush=True)
    end = time.monotonic() + duration
    seq = 0
    while time.monotonic() < end:
        now = clock.time()
        seq += 1
        plan = LeaderPlan(SCHEMA_VERSION, "lab", 0, seq, now, 0.4 * (now - START), [0.4] * 20, 0.05, (0, 0, 0), 1)
        publisher.put(encode(plan))
        time.sleep(0.05)
    server.close()
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
