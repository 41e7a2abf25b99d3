"""Fleet communication figures on loopback: plan latency, encoding cost, clock-sync accuracy.

    python bench/comms.py [--samples 2000] [--json]

* plan latency: a LeaderPlan published by one Zenoh session and decoded by a subscriber in
  another (tcp/127.0.0.1, multicast off), one-way, measured on one monotonic clock; baseline:
  the same bytes over a plain TCP socket on loopback, in the same run;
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
import numpy as np

from comms import topics
from comms.clock import ClockServer, ClockSynchronizer, FleetClock, SkewedClock
from comms.messages import SCHEMA_VERSION, LeaderPlan, decode, encode
from comms.session import SessionSettings, free_loopback_port, open_session


def sample_plan(seq: int, stamp: float) -> LeaderPlan:
    return LeaderPlan(SCHEMA_VERSION, "bench", 0, seq, stamp, 1.0, [0.4] * 20, 0.05, (0.0, 0.0, 0.0), 1)


def summary(name: str, values_s, **extra) -> dict:
    ms = np.asarray(values_s) * 1e3
    return {
        "measure": name,
        "median_ms": round(float(np.median(ms)), 4),
        "p95_ms": round(float(np.percentile(ms, 95)), 4),
        **extra,
    }


def zenoh_latency(samples: int) -> dict:
    port = free_loopback_port()
    publisher_session = open_session(SessionSettings(listen=(f"tcp/127.0.0.1:{port}",)))
    subscriber_session = open_session(SessionSettings(connect=(f"tcp/127.0.0.1:{port}",)))
    latencies: list[float] = []
    done = threading.Event()

    def on_sample(sample) -> None:
        message = decode(sample.payload.to_bytes())
        latencies.append(time.monotonic() - message.stamp)
        if len(latencies) >= samples:
            done.set()

    subscriber = subscriber_session.declare_subscriber(topics.leader_plan("bench"), on_sample)
    publisher = publisher_session.declare_publisher(topics.leader_plan("bench"))
    time.sleep(0.5)  # let the sessions connect
    for seq in range(1, samples + 200):
        publisher.put(encode(sample_plan(seq, time.monotonic())))
        time.sleep(0.001)
        if done.is_set():
            break
    done.wait(5.0)
    subscriber.undeclare()
    subscriber_session.close()
    publisher_session.close()
    return summary("plan latency, zenoh", latencies[50:], samples=len(latencies))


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
    return summary("plan latency, plain TCP (baseline)", latencies[50:], samples=len(latencies) - 50)


def codec() -> list[dict]:
    message = sample_plan(1, 1.0)
    payload = encode(message)
    encode_s = [timeit.timeit(lambda: encode(message), number=100) / 100 for _ in range(200)]
    decode_s = [timeit.timeit(lambda: decode(payload), number=100) / 100 for _ in range(200)]
    return [summary("encode LeaderPlan", encode_s, bytes=len(payload)), summary("decode LeaderPlan", decode_s)]


def clock_sync() -> dict:
    port = free_loopback_port()
    master_session = open_session(SessionSettings(listen=(f"tcp/127.0.0.1:{port}",)))
    follower_session = open_session(SessionSettings(connect=(f"tcp/127.0.0.1:{port}",)))
    master = FleetClock(SkewedClock(offset=0.1, drift=-30e-6))
    server = ClockServer(master_session, "bench", 0, master)
    follower = FleetClock(SkewedClock(offset=-0.4, drift=100e-6))
    sync = ClockSynchronizer(follower_session, "bench", 1, follower)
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
    return summary("clock offset error", errors, injected_offset_s=-0.5, injected_drift_ppm=130)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=2000, help="latency samples per transport")
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    args = parser.parse_args(argv)
    rows = [zenoh_latency(args.samples), tcp_latency(args.samples), *codec(), clock_sync()]
    for row in rows:
        if args.json:
            print(json.dumps(row), flush=True)
        else:
            extra = ", ".join(f"{k} {v}" for k, v in row.items() if k not in ("measure", "median_ms", "p95_ms"))
            print(f"{row['measure']:36s} median {row['median_ms']:8.4f} ms  p95 {row['p95_ms']:8.4f} ms  {extra}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
