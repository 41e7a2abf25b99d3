"""A stand-in leader in its own process: fleet clock master (skewed) and a plan publisher.

    python tests/peers/leader_peer.py PORT DURATION CLOCK_OFFSET [FORMATION_VERSION [START]]

Listens on tcp/127.0.0.1:PORT (multicast off), answers clock queries with its own (skewed)
clock and publishes a LeaderPlan every 50 ms whose s grows at 0.4 m/s of its fleet time from
fleet time START (default -1000 s, before any fleet time: the fleet clock counts from this
machine's boot, so a fixed START in its range made the plans stand still on a machine up for
less than that; "+S": S seconds after this peer started; s is 0 before), with the given
formation version (default 1).
Prints READY when listening and exits after DURATION seconds. Each start is a new incarnation.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from comms import topics
from comms.clock import ClockServer, FleetClock, SkewedClock
from comms.messages import LeaderPlan
from comms.publisher import PLAN_QOS, Identity, Publisher
from comms.session import SessionSettings, open_session


def main() -> int:
    port, duration, offset = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
    version = int(sys.argv[4]) if len(sys.argv) > 4 else 1
    start_text = sys.argv[5] if len(sys.argv) > 5 else "-1000"
    session = open_session(SessionSettings(listen=(f"tcp/127.0.0.1:{port}",)))
    clock = FleetClock(SkewedClock(offset=offset, drift=100e-6))
    start = clock.time() + float(start_text[1:]) if start_text.startswith("+") else float(start_text)
    identity = Identity.new("lab", 0)
    server = ClockServer(session, identity, clock)
    plans = Publisher(session, topics.leader_plan("lab"), LeaderPlan, identity, clock.time, PLAN_QOS)
    print("READY", flush=True)
    end = time.monotonic() + duration
    while time.monotonic() < end:
        now = clock.time()
        moving = now >= start
        plans.put(
            s=0.4 * max(now - start, 0.0),
            s_dot=[0.4 if moving else 0.0] * 20,
            dt=0.05,
            pose=(0.0, 0.0, 0.0),
            formation_version=version,
        )
        time.sleep(0.05)
    server.close()
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
