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
  fast against a master with its own offset, sampled for 3 s with periodic resync;
* hearing the fleet: the CPU of a follower's process of the scenario `ten` (a loop at 50 Hz,
  nothing else) that hears what such a follower hears from another process: the states of the
  nine others at the fleet's default state rate (10 Hz) and the leader's plan every 20 ms; per
  cycle, over one-second windows, with each message handled on arrival on Zenoh's thread (the
  baseline) and taken by the loop once a cycle (:meth:`comms.receiver.Receiver.take`, as the
  agent does), alternated three times.

Prints median and p95 of each, or with ``--json`` one JSON object per line.
"""

from __future__ import annotations

import argparse
import json
import resource
import socket
import struct
import subprocess
import sys
import threading
import time
import timeit

import _paths  # noqa: F401 (first: puts the repository on sys.path, keeps bench/can.py from shadowing python-can)
import numpy as np

from comms import topics
from comms.clock import ClockServer, ClockSynchronizer, FleetClock, SkewedClock
from comms.messages import SCHEMA_VERSION, LeaderPlan, RobotState, decode, encode
from comms.publisher import PLAN_QOS, Identity, Publisher, Qos
from comms.receiver import Receiver
from comms.session import SessionSettings, free_loopback_port, open_session
from robot_agent.config.robot import FleetNetwork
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


HEARD_ROBOTS = 9  # the others a robot of the scenario `ten` hears
CYCLE_S = 0.02  # the loops' period, and the leader's plans' [s]
STATE_EVERY = round(1.0 / (FleetNetwork().state_rate * CYCLE_S))  # a state every this many cycles


def _state(sender: int, seq: int) -> RobotState:
    return RobotState(
        version=SCHEMA_VERSION, fleet="bench", sender=sender, incarnation=1, seq=seq, stamp=float(seq),
        role="follower", pose=(0.01 * seq, 0.0, 0.0), reference=(0.0, 0.0, 0.0), errors=(0.0, 0.0, 0.0),
        confidence=1.0, cycle_ms=1.0, solve_ms=0.5, solver_status="optimal", fallbacks=0, safety_state="running",
    )  # fmt: skip


def _publish_fleet(port: int, seconds: float) -> None:
    """A process of its own: the leader's plan every cycle and HEARD_ROBOTS robots' states
    every STATE_EVERY cycles (robots 0, the leader, to HEARD_ROBOTS - 1) for ``seconds``."""
    session = open_session(SessionSettings(listen=(f"tcp/127.0.0.1:{port}",)))
    plans = session.declare_publisher(topics.leader_plan("bench"))
    states = [session.declare_publisher(topics.robot_state("bench", robot)) for robot in range(HEARD_ROBOTS)]
    start, cycle = time.monotonic(), 0
    while time.monotonic() < start + seconds:
        cycle += 1
        plans.put(encode(sample_plan(cycle, float(cycle))))
        if cycle % STATE_EVERY == 0:
            for robot, publisher in enumerate(states):
                publisher.put(encode(_state(robot, cycle)))
        time.sleep(max(0.0, start + cycle * CYCLE_S - time.monotonic()))
    session.close()


def _hear_fleet(port: int, taken: bool, seconds: float) -> dict:
    """A process of its own: a loop at 50 Hz hearing the plans and states (on arrival, or
    ``taken`` each cycle); the process's CPU seconds a cycle in each one-second window, and the
    messages heard."""
    session = open_session(SessionSettings(connect=(f"tcp/127.0.0.1:{port}",)))
    heard = [0]

    def count(_message) -> None:
        heard[0] += 1

    options: dict = {"queued": 64} if taken else {"on_message": count}
    receivers = [Receiver(session, topics.leader_plan("bench"), LeaderPlan, "bench", senders={0}, **options)]
    receivers += [
        Receiver(session, topics.robot_state("bench", robot), RobotState, "bench", senders={robot}, **options)
        for robot in range(HEARD_ROBOTS)
    ]
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and not all(receiver.take() or receiver.accepted for receiver in receivers):
        time.sleep(CYCLE_S)  # until every robot is heard

    def cpu() -> float:
        usage = resource.getrusage(resource.RUSAGE_SELF)
        return usage.ru_utime + usage.ru_stime

    windows, cycles = [], 0
    heard[0] = 0
    window_start, window_cpu = time.monotonic(), cpu()
    end = window_start + seconds
    while time.monotonic() < end:
        for receiver in receivers:
            heard[0] += len(receiver.take())
        cycles += 1
        time.sleep(CYCLE_S)
        if time.monotonic() - window_start >= 1.0:
            windows.append((cpu() - window_cpu) / cycles)
            window_start, window_cpu, cycles = time.monotonic(), cpu(), 0
    for receiver in receivers:
        receiver.close()
    session.close()
    return {"per_cycle_s": windows, "heard": heard[0]}


def hearing_the_fleet(seconds: float = 8.0, pairs: int = 3) -> list[dict]:
    """The CPU a cycle of a follower's process hearing its fleet (module docstring): the
    publishers and the listener each a process of this script."""
    per_cycle: dict[bool, list[float]] = {False: [], True: []}
    heard = {False: 0, True: 0}
    for _ in range(pairs):
        for taken in (False, True):
            port = free_loopback_port()
            publisher = subprocess.Popen([sys.executable, __file__, "--publish-fleet", f"{port}", f"{seconds + 15.0}"])
            try:
                mode = "taken" if taken else "arrival"
                listener = subprocess.run(
                    [sys.executable, __file__, "--hear-fleet", f"{port}", mode, f"{seconds}"],
                    capture_output=True, text=True, timeout=seconds + 60.0, check=True,
                )  # fmt: skip
            finally:
                publisher.terminate()
                publisher.wait(10.0)
            result = json.loads(listener.stdout.strip().splitlines()[-1])
            per_cycle[taken] += result["per_cycle_s"]
            heard[taken] += result["heard"]
    rows = []
    for taken, name in ((False, "on arrival (baseline)"), (True, "taken by the loop each cycle")):
        cpu_percent = 100.0 * float(np.median(per_cycle[taken])) / CYCLE_S
        name = f"hearing the fleet of `ten`, CPU a cycle: {name}"
        rows.append(timing(name, per_cycle[taken], cpu_percent=round(cpu_percent, 2), messages_heard=heard[taken]))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=2000, help="latency samples per transport")
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    parser.add_argument("--publish-fleet", nargs=2, metavar=("PORT", "SECONDS"), help=argparse.SUPPRESS)
    parser.add_argument("--hear-fleet", nargs=3, metavar=("PORT", "MODE", "SECONDS"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.publish_fleet:  # the processes of hearing_the_fleet
        _publish_fleet(int(args.publish_fleet[0]), float(args.publish_fleet[1]))
        return 0
    if args.hear_fleet:
        port, mode, seconds = args.hear_fleet
        print(json.dumps(_hear_fleet(int(port), mode == "taken", float(seconds))))
        return 0
    rows = [
        zenoh_latency(args.samples, checked=False),
        zenoh_latency(args.samples, checked=True, qos=Qos()),
        zenoh_latency(args.samples, checked=True),
        tcp_latency(args.samples),
        *codec(),
        clock_sync(),
        *hearing_the_fleet(),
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
