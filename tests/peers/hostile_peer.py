"""A hostile or broken fleet member in its own process, for the fleet-network hazard tests.

    python tests/peers/hostile_peer.py MODE PORT [PORT ...]

Connects to tcp/127.0.0.1:PORT (each PORT given; multicast off), prints READY, does MODE for
about 1.5 s and exits. Modes:

* ``future-plan``: plans stamped 100 s ahead, as a non-leader (id 5) and forging the leader's
  id 0 with an incarnation of its own, at an absurd s and the highest ṡ the schema allows;
* ``absurd-plan``: plans that pass msgpack but not the schema: dt = 1e-30, stamp -1e300,
  s = 1e300, ṡ = 10 m/s (sent without validation);
* ``poison-seq``: an operator command (id 200) with seq 2^63 - 1 on both command topics;
* ``stop-then-resume``: as operator 200, on the fleet clock: an emergency stop and at once a
  resume (stamped 1 ms before the stop, so that it cannot clear it in a later cycle either; in
  one cycle a stop must win anyway);
* ``clock-liar``: answers clock queries 30 s ahead, as the time master's id 0 with the master's
  own incarnation (learned by asking it) and as id 0 with an incarnation of its own;
* ``oversized``: payloads of 20 KiB and 1 MiB on the plan and command topics;
* ``replay PLANFILE``: the plan stored in PLANFILE (a capture of an earlier leader process),
  sent on as that process would have: later seqs, stamped now on the fleet clock, forty times.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import msgspec

from comms import topics
from comms.clock import ClockSynchronizer, FleetClock
from comms.messages import SCHEMA_VERSION, ClockReply, ClockRequest, Command, LeaderPlan, decode, encode
from comms.publisher import Identity
from comms.session import SessionSettings, open_session

FLEET = "lab"
DURATION = 1.5


def forged_plan(sender: int, incarnation: int, seq: int, **changes) -> LeaderPlan:
    fields = dict(
        version=SCHEMA_VERSION, fleet=FLEET, sender=sender, incarnation=incarnation, seq=seq, stamp=0.0,
        s=9.9e6, s_dot=[10.0] * 20, dt=0.05, pose=(0.0, 0.0, 0.0), formation_version=1,
    )  # fmt: skip
    fields.update(changes)
    return LeaderPlan(**fields)


def repeat(action) -> None:
    end = time.monotonic() + DURATION
    seq = 0
    while time.monotonic() < end:
        seq += 1
        action(seq)
        time.sleep(0.05)


def future_plan(session) -> None:
    plans = session.declare_publisher(topics.leader_plan(FLEET))
    clock = synchronized(session)

    def send(seq: int) -> None:
        for sender in (5, 0):
            plans.put(encode(forged_plan(sender, 424242, seq, stamp=clock.time() + 100.0)))

    repeat(send)


def absurd_plan(session) -> None:
    plans = session.declare_publisher(topics.leader_plan(FLEET))
    clock = synchronized(session)
    changes = [{"dt": 1e-30}, {"stamp": -1e300}, {"s": 1e300}, {"s_dot": [10.0] * 20, "s": 1.0}, {"dt": -1.0}]

    def send(seq: int) -> None:
        for change in changes:
            plan = forged_plan(0, 777, seq, **{"stamp": clock.time(), **change})
            plans.put(msgspec.msgpack.encode(plan))  # no validation: what a broken sender puts

    repeat(send)


def poison_seq(session) -> None:
    for key in (topics.command(FLEET), topics.emergency_stop(FLEET)):
        publisher = session.declare_publisher(key)
        command = Command(
            version=SCHEMA_VERSION, fleet=FLEET, sender=200, incarnation=99, seq=2**63 - 1, stamp=1.0,
            action="resume", target=-1,
        )  # fmt: skip
        for _ in range(10):
            publisher.put(encode(command))
            time.sleep(0.02)


def stop_then_resume(session) -> None:
    clock = synchronized(session)
    identity = Identity.new(FLEET, 200)
    estop = session.declare_publisher(topics.emergency_stop(FLEET))
    operator = session.declare_publisher(topics.command(FLEET))
    time.sleep(0.3)

    def command(seq: int, action: str, stamp: float) -> bytes:
        return encode(
            Command(
                version=SCHEMA_VERSION, fleet=FLEET, sender=200, incarnation=identity.incarnation, seq=seq,
                stamp=stamp, action=action, target=-1,
            )
        )  # fmt: skip

    now = clock.time()
    estop.put(command(1, "emergency_stop", now))
    # The resume three times, as omni-fleet sends a command (one seq: a robot acts on it once):
    # a lost sample must not let the test pass without a resume to refuse.
    resume = command(2, "resume", now - 0.001)
    for _ in range(3):
        operator.put(resume)
        time.sleep(0.02)
    time.sleep(0.5)


def clock_liar(session) -> None:
    master = synchronized(session)  # learn the master's incarnation by asking it, as any peer can
    stolen = learn_master_incarnation(session)

    def on_query(query) -> None:
        try:
            request = decode(query.payload.to_bytes())
        except Exception:
            return
        if not isinstance(request, ClockRequest):
            return
        ahead = master.time() + 30.0
        for incarnation in (stolen, 31337):
            reply = ClockReply(
                version=SCHEMA_VERSION, fleet=FLEET, sender=0, incarnation=incarnation, seq=request.seq,
                t1=request.t1, t2=ahead, t3=ahead,
            )  # fmt: skip
            query.reply(topics.clock(FLEET), encode(reply))

    queryable = session.declare_queryable(topics.clock(FLEET), on_query)
    time.sleep(DURATION + 1.5)
    queryable.undeclare()


def oversized(session) -> None:
    for key in (topics.leader_plan(FLEET), topics.command(FLEET), topics.emergency_stop(FLEET)):
        publisher = session.declare_publisher(key)
        for size in (20 * 1024, 1024 * 1024):
            publisher.put(b"\x93" + b"\x00" * size)
            time.sleep(0.05)
    time.sleep(0.5)


def replay(session, plan_file: str) -> None:
    old = decode(Path(plan_file).read_bytes())
    clock = synchronized(session)
    plans = session.declare_publisher(topics.leader_plan(FLEET))
    for step in range(1, 41):
        plans.put(encode(msgspec.structs.replace(old, seq=old.seq + 1000 + step, stamp=clock.time())))
        time.sleep(0.025)


def synchronized(session) -> FleetClock:
    clock = FleetClock()
    ClockSynchronizer(session, Identity.new(FLEET, 66), clock).synchronize(exchanges=4, timeout=5.0)
    return clock


def learn_master_incarnation(session) -> int:
    request = ClockRequest(version=SCHEMA_VERSION, fleet=FLEET, sender=66, incarnation=66, seq=1, t1=1.0)
    for reply in session.get(topics.clock(FLEET), payload=encode(request), timeout=2.0):
        if reply.ok is not None:
            answer = decode(reply.ok.payload.to_bytes())
            if isinstance(answer, ClockReply) and answer.sender == 0:
                return answer.incarnation
    raise SystemExit("hostile_peer: no time master to learn from")


MODES = {
    "future-plan": future_plan,
    "absurd-plan": absurd_plan,
    "poison-seq": poison_seq,
    "stop-then-resume": stop_then_resume,
    "clock-liar": clock_liar,
    "oversized": oversized,
}


def main() -> int:
    mode, rest = sys.argv[1], sys.argv[2:]
    plan_file = rest.pop(0) if mode == "replay" else None
    session = open_session(SessionSettings(connect=tuple(f"tcp/127.0.0.1:{port}" for port in rest)))
    try:
        time.sleep(0.5)  # let the links come up
        print("READY", flush=True)
        if mode == "replay":
            replay(session, plan_file)
        else:
            MODES[mode](session)
        print("DONE", flush=True)
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
