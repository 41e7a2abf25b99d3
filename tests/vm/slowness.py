"""How many times slower this computer runs the CAN rigs than another one.

The workload is what the CAN tests spend their time on: SDO round trips between canopen's client
and the simulated EPOS4 (:mod:`drivers.sim`) on python-can's virtual bus, so Python, threads
waking each other and the locks between them, the same code on both computers (the virtual bus
on both, so SocketCAN itself is not in the figure). The best of three runs of 100 uploads counts,
so a momentary stall does not. The guest runner (``tests/vm/guest.py``) measures it on the host,
then in the guest, and gives the guest's tests ``OMNI_SLOWNESS`` = guest time / host time; the
CAN tests' timeouts and bounds are multiplied by it (``tests/can_helpers.py``). On a machine
that runs the tests directly, nothing sets it and the factor is 1.

    python tests/vm/slowness.py                  # seconds of one run of the workload here
    python tests/vm/slowness.py --against 0.05   # the factor against a computer that took 0.05 s
"""

from __future__ import annotations

import argparse
import time
import uuid

import canopen

from drivers import cia402
from drivers.can_bus import open_bus
from drivers.epos import DEFAULT_DCF
from drivers.sim import SimulatedDrives

UPLOADS = 100


def reference_seconds(repeats: int = 3) -> float:
    """The shortest of ``repeats`` runs of :data:`UPLOADS` SDO uploads [s]."""
    spec = f"virtual:slowness-{uuid.uuid4().hex}"
    drive_bus, host_bus = open_bus(spec), open_bus(spec)
    drives = SimulatedDrives(drive_bus, node_ids=(1,)).start()
    network = canopen.Network(host_bus)
    network.connect()
    try:
        node = network.add_node(1, str(DEFAULT_DCF))
        node.sdo.RESPONSE_TIMEOUT = 10.0
        best = float("inf")
        for _ in range(repeats):
            start = time.perf_counter()
            for _ in range(UPLOADS):
                node.sdo.upload(cia402.STATUSWORD, 0)
            best = min(best, time.perf_counter() - start)
        return best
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
