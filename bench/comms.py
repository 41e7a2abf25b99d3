"""Fleet communication figures on loopback: plan latency, encoding cost, clock-sync accuracy.

    python bench/comms.py [--samples 2000] [--json]

* plan latency: a LeaderPlan published by one Zenoh session and received in another
  (tcp/127.0.0.1, multicast off), one-way, measured on one monotonic clock: once decoded only
  (the baseline), and through the agent's own path with every check on (Publisher, Receiver
  admitting only the leader, the follower's plan checks), once with Zenoh's default QoS and
  once with the plans' real-time priority; and the same bytes over a plain TCP socket on
  loopback, in the same run;
* encode / decode: time per LeaderPlan (20 steps);
* clock sync: offset error after synchronizing a follower whose clock is 0.4 s off and 100 ppm
  fast against a master with its own offset, sampled for 3 s with periodic resync.

Prints median and p95 of each, or with ``--json`` one JSON object per line.
"""

from __future__ import annotations

import argparse
import json
import socket
import struct
import sys
import threading
import time
import timeit

import _paths  # noqa: F401 (first: puts the repository on sys.path, keeps bench/can.py from shadowing python-can)

from comms import topics
from comms.clock import ClockServer, ClockSynchronizer, FleetClock, SkewedClock
from comms.messages import SCHEMA_VERSION, LeaderPlan, decode, encode
from comms.publisher import PLAN_QOS, Identity, Publisher, Qos
from comms.receiver import Receiver
from comms.session import SessionSettings, free_loopback_port, open_session
from robot_agent.formation.reference import PlanLimits, ReferenceEstimator
from tools.machine_pace import timing

PLAN_FIELDS = dict(s_dot=[0.4] * 20, dt=0.05, pose=(0.0, 0.0, 0.0), formation_version=1)


def sample_plan(seq: int, stamp: float) -> LeaderPlan:
    return LeaderPlan(
        version=SCHEMA_VERSION, fleet="bench", sender=0, incarnation=1, seq=seq, stamp=stamp, s=1.0, **PLAN_FIELDS
    )


def zenoh_latency(samples: int, checked: bool, qos: Qos | None = PLAN_QOS) -> dict:
    """Publish → received, over Zenoh on loopback. ``checked``: the agent's own path, every check
    on (the leader's Publisher, with ``qos``; a Receiver that admits only the leader and keeps
    order per incarnation; the follower's plan checks against the fleet's limits). Otherwise the
    baseline: a raw put with Zenoh's default QoS and a subscriber that only decodes."""
    port = free_loopback_port()
    publisher_session = open_session(SessionSettings(listen=(f"tcp/127.0.0.1:{port}",)))
    subscriber_session = open_session(SessionSettings(connect=(f"tcp/127.0.0.1:{port}",)))
    latencies: list[float] = []
    done = threading.Event()
    start = time.monotonic()

    def record(message) -> None:
        latencies.append(time.monotonic() - message.stamp)
        if len(latencies) >= samples:
            done.set()

    key = topics.leader_plan("bench")
    if checked:
        estimator = ReferenceEstimator(None, None, 1, limits=PlanLimits(formation_version=1))

        def consumer(plan: LeaderPlan) -> None:
            if estimator.offer(plan, time.monotonic()) is None:
                record(plan)

        receiver = Receiver(subscriber_session, key, LeaderPlan, "bench", on_message=consumer, senders={0})
        plans = Publisher(publisher_session, key, LeaderPlan, Identity.new("bench", 0), time.monotonic, qos)
        send = lambda seq: plans.put(s=0.4 * (time.monotonic() - start), **PLAN_FIELDS)  # noqa: E731
        close = receiver.close
    else:
        subscriber = subscriber_session.declare_subscriber(
            key, lambda sample: record(decode(sample.payload.to_bytes()))
        )
        publisher = publisher_session.declare_publisher(key)
        send = lambda seq: publisher.put(encode(sample_plan(seq, time.monotonic())))  # noqa: E731
        close = subscriber.undeclare
    time.sleep(0.5)  # let the sessions connect
    for seq in range(1, samples + 200):
        send(seq)
        time.sleep(0.001)
        if done.is_set():
            break
    done.wait(5.0)
    close()
    subscriber_session.close()
    publisher_session.close()
    name = "plan latency, zenoh, decode only (baseline)"
    if checked:
        name = f"plan latency, zenoh, checks, {'real-time' if qos is PLAN_QOS else 'default QoS'}"
    return timing(name, latencies[50:], samples=len(latencies))


def tcp_latency(samples: int) -> dict:
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    client = socket.create_connection(server.getsockname())
    connection, _ = server.accept()
    for sock in (client, connection):
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    latencies = []
    for seq in range(1, samples + 50):
        payload = encode(sample_plan(seq, time.monotonic()))
        client.sendall(struct.pack("<I", len(payload)) + payload)
        (length,) = struct.unpack("<I", connection.recv(4, socket.MSG_WAITALL))
        message = decode(connection.recv(length, socket.MSG_WAITALL))
        latencies.append(time.monotonic() - message.stamp)
        time.sleep(0.001)
    for sock in (client, connection, server):
        sock.close()
    return timing("plan latency, plain TCP (baseline)", latencies[50:], samples=len(latencies) - 50)


def codec() -> list[dict]:
    message = sample_plan(1, 1.0)
    payload = encode(message)
    encode_s = [timeit.timeit(lambda: encode(message), number=100) / 100 for _ in range(200)]
    decode_s = [timeit.timeit(lambda: decode(payload), number=100) / 100 for _ in range(200)]
    return [timing("encode LeaderPlan", encode_s, bytes=len(payload)), timing("decode LeaderPlan", decode_s)]


def clock_sync() -> dict:
    port = free_loopback_port()
    master_session = open_session(SessionSettings(listen=(f"tcp/127.0.0.1:{port}",)))
    follower_session = open_session(SessionSettings(connect=(f"tcp/127.0.0.1:{port}",)))
    master = FleetClock(SkewedClock(offset=0.1, drift=-30e-6))
    server = ClockServer(master_session, Identity.new("bench", 0), master)
    follower = FleetClock(SkewedClock(offset=-0.4, drift=100e-6))
    sync = ClockSynchronizer(follower_session, Identity.new("bench", 1), follower)
    sync.synchronize(exchanges=16)
    sync.start(period=0.25)
    errors = []
    end = time.monotonic() + 3.0
    while time.monotonic() < end:
        errors.append(abs(follower.time() - master.time()))
        time.sleep(0.01)
    sync.close()
    server.close()
    follower_session.close()
    master_session.close()
    return timing("clock offset error", errors, injected_offset_s=-0.5, injected_drift_ppm=130)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=2000, help="latency samples per transport")
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    args = parser.parse_args(argv)
    rows = [
        zenoh_latency(args.samples, checked=False),
        zenoh_latency(args.samples, checked=True, qos=Qos()),
        zenoh_latency(args.samples, checked=True),
        tcp_latency(args.samples),
        *codec(),
        clock_sync(),
    ]
    for row in rows:
        if args.json:
            print(json.dumps(row), flush=True)
        else:
            extra = ", ".join(f"{k} {v}" for k, v in row.items() if k not in ("measure", "median_ms", "p95_ms"))
            print(f"{row['measure']:36s} median {row['median_ms']:8.4f} ms  p95 {row['p95_ms']:8.4f} ms  {extra}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
