"""How many times slower this computer runs the CAN rigs than another one.

The workload is what the CAN tests spend their time on: SDO round trips between canopen's client
and the simulated EPOS4 (:mod:`drivers.sim`) on python-can's virtual bus, so Python, threads
waking each other and the locks between them, the same code on both computers (the virtual bus
on both, so SocketCAN itself is not in the figure), with the drive's threads on one CPU and the
master's on another. The median of nine runs of 100 uploads counts, so neither a momentary
stall nor a lucky run does. The guest runner (``tests/vm/guest.py``) measures it on the host,
then in the guest, and gives the guest's tests ``OMNI_SLOWNESS`` = guest time / host time; the
CAN tests' timeouts and bounds are multiplied by it (``tests/can_helpers.py``). On a machine
that runs the tests directly, nothing sets it and the factor is 1.

    python tests/vm/slowness.py                  # seconds of one run of the workload here
    python tests/vm/slowness.py --against 0.05   # the factor against a computer that took 0.05 s
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
import uuid

import canopen

from drivers import cia402
from drivers.can_bus import open_bus
from drivers.epos_settings import DEFAULT_DCF
from drivers.sim import SimulatedDrives

UPLOADS = 100


def reference_seconds(repeats: int = 9) -> float:
    """The median of ``repeats`` runs of :data:`UPLOADS` SDO uploads [s].

    Not the shortest: this host has two speeds for the same workload, 14-24 ms when the master's
    and the drives' threads wake each other across its two cores (most runs, and what the tests
    run at), 5.5-7 ms now and then when the scheduler puts them on one. The best of three caught
    the fast one in about a third of the runs, and the guest's factor came out 78 instead of
    about 17 (a scaled 0.5 s heartbeat timeout waited 39 s)."""
    spec = f"virtual:slowness-{uuid.uuid4().hex}"
    drive_bus, host_bus = open_bus(spec), open_bus(spec)
    # The drive's threads on one CPU, the master's on another (threads keep the CPUs of the
    # thread that started them): the cross-CPU wake-ups the tests pay for, in every run.
    cpus = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpus[-1]})
    drives = SimulatedDrives(drive_bus, node_ids=(1,)).start()
    os.sched_setaffinity(0, {cpus[0]})
    network = canopen.Network(host_bus)
    network.connect()
    try:
        node = network.add_node(1, str(DEFAULT_DCF))
        node.sdo.RESPONSE_TIMEOUT = 10.0
        seconds = []
        for _ in range(repeats):
            start = time.perf_counter()
            for _ in range(UPLOADS):
                node.sdo.upload(cia402.STATUSWORD, 0)
            seconds.append(time.perf_counter() - start)
        return statistics.median(seconds)
    finally:
        network.disconnect()
        drives.close()
        drive_bus.shutdown()
        host_bus.shutdown()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--against", type=float, help="the other computer's time for the workload [s]")
    args = parser.parse_args()
    seconds = reference_seconds()
    print(f"{max(1.0, seconds / args.against):.2f}" if args.against else f"{seconds:.5f}")


if __name__ == "__main__":
    main()
