"""Simulated EPOS4 drives in a process of their own, on a real CAN interface, as on a robot:

    python -m drivers.sim --can socketcan:vcan0 [--nodes 1,2,3] [--encoder-counts 2000]

The drives boot (their boot-up messages go out), then follow CiA 301/402 on the bus until the
process gets SIGTERM or SIGINT (exit 0). A driver in another process (``omni-agent --hil`` with
the robot file's ``[drives] can`` on the same interface) talks to them exactly as to real drives;
when that process dies, they see only the host heartbeat stop, as real drives would. With
``--status S`` a line with each node's NMT state, CiA 402 state and motor speed is printed every
S seconds. A bad option or a bus that cannot be opened is one line on stderr and exit 2.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

from drivers import cia402
from drivers.can_bus import BusError, open_bus
from drivers.sim import MotorSettings, SimulatedDrives

NMT_NAMES = {
    cia402.NMT_STATE_OPERATIONAL: "operational",
    cia402.NMT_STATE_PRE_OPERATIONAL: "pre-operational",
    cia402.NMT_STATE_STOPPED: "stopped",
}


def _node_ids(text: str) -> tuple[int, ...]:
    try:
        ids = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected node ids like 1,2,3, got {text!r}") from None
    if not ids or any(not 1 <= node_id <= 127 for node_id in ids) or len(set(ids)) != len(ids):
        raise argparse.ArgumentTypeError(f"node ids must be distinct, 1..127: {text!r}")
    return ids


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m drivers.sim", description=__doc__.split("\n\n")[0].rstrip(":") + "."
    )
    parser.add_argument("--can", required=True, help="the bus: socketcan:vcan0, socketcan:can0, virtual:NAME")
    parser.add_argument("--nodes", type=_node_ids, default=(1, 2, 3), help="CANopen node ids (default 1,2,3)")
    parser.add_argument(
        "--encoder-counts", type=int, default=2000, help="increments per motor turn after quadrature (default 2000)"
    )
    parser.add_argument("--status", type=_positive, metavar="S", help="print each node's state every S seconds")
    parser.add_argument("--log-level", default="WARNING", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    return parser.parse_args(argv)


def status_line(drives: SimulatedDrives) -> str:
    """``node 1: operational OPERATION_ENABLED 1146 rpm; node 2: ...``"""
    parts = []
    for node_id, node in drives.nodes.items():
        nmt = NMT_NAMES.get(node.nmt_state, "booting")
        parts.append(f"node {node_id}: {nmt} {node.state.name} {node.velocity_rpm:.0f} rpm")
    return "; ".join(parts)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if args.encoder_counts <= 0:
        print("python -m drivers.sim: --encoder-counts must be positive", file=sys.stderr)
        return 2
    try:
        bus = open_bus(args.can)
    except BusError as exc:
        print(f"python -m drivers.sim: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())
    drives = SimulatedDrives(bus, args.nodes, motor=MotorSettings(encoder_counts_per_turn=args.encoder_counts))
    try:
        drives.start()
        print(f"simulated EPOS4 nodes {', '.join(map(str, args.nodes))} on {args.can}", flush=True)
        while not stop.wait(args.status or 3600.0):
            print(status_line(drives), flush=True)
    finally:
        drives.close()
        bus.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
