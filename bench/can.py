"""CAN traffic and driver cost of the cyclic wheel control, against the simulated EPOS4 drives.

    python bench/can.py [--seconds 3] [--json] [--can socketcan:vcan0]

For control rates of 50 and 100 Hz, the driver runs ``set_wheel_speeds`` + ``read()`` every
period while a third bus on the same virtual channel counts every frame. Bus load is given in %
of 1 Mbit/s with the worst-case bit count of a CAN 2.0A frame (44 + 8n bits plus worst-case bit
stuffing, plus 3 bits of interframe space). The time per ``set_wheel_speeds`` + ``read()`` is
measured from Python (median, p95), and the simulated drives' CPU (their threads': the bus
notifier that handles every frame they receive, their motors' clock, their heartbeat producers)
in % of one core over the measurement, what the simulation pays per robot. With ``--can`` the
three buses are opened on that channel instead (a real SocketCAN socket: ``socketcan:vcan0``,
e.g. in the test guest of ``tests/vm/``:
``python tests/vm/guest.py -- python bench/can.py --can socketcan:vcan0``); nothing else may be
on it then, since the monitor counts every frame.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
import uuid

import _paths  # noqa: F401 (first: puts the repository on sys.path, keeps bench/can.py from shadowing python-can)
import numpy as np

from drivers.can_bus import open_bus
from drivers.epos import EposBank
from drivers.sim import SimulatedDrives
from robot_agent.runtime.cpu_usage import CpuMeter

BITRATE = 1_000_000


def frame_bits(data_length: int) -> int:
    """Worst-case bits on the wire of a standard CAN data frame with ``data_length`` bytes."""
    stuffed = 34 + 8 * data_length  # the bits subject to stuffing
    return 44 + 8 * data_length + (stuffed - 1) // 4 + 3


def run(rate_hz: float, seconds: float, spec: str | None = None) -> dict:
    spec = spec or f"virtual:bench-{uuid.uuid4().hex}"
    drive_bus, host_bus, monitor = open_bus(spec), open_bus(spec), open_bus(spec)
    drives = SimulatedDrives(drive_bus).start()
    bank = EposBank(host_bus)
    bank.start()
    counts = {"frames": 0, "bits": 0}
    stop = threading.Event()

    def count() -> None:
        while not stop.is_set():
            message = monitor.recv(0.1)
            if message is not None:
                counts["frames"] += 1
                counts["bits"] += frame_bits(len(message.data))

    counter = threading.Thread(target=count, daemon=True)
    counter.start()
    period = 1.0 / rate_hz
    times = []
    started = time.monotonic()
    next_cycle = started
    speeds = np.array([5.0, -5.0, 2.0])
    counts.update(frames=0, bits=0)
    meter = CpuMeter(drives.owns_thread)
    while time.monotonic() - started < seconds:
        t0 = time.perf_counter()
        bank.set_wheel_speeds(speeds)
        bank.read()
        times.append(time.perf_counter() - t0)
        next_cycle += period
        time.sleep(max(0.0, next_cycle - time.monotonic()))
    elapsed = time.monotonic() - started
    frames, bits = counts["frames"], counts["bits"]
    usage = meter.usage()
    stop.set()
    counter.join(1.0)
    bank.close()
    drives.close()
    for bus in (drive_bus, host_bus, monitor):
        bus.shutdown()
    ms = np.asarray(times) * 1e3
    return {
        "rate_hz": rate_hz,
        "frames_per_s": round(frames / elapsed, 1),
        "bus_load_percent": round(100.0 * bits / elapsed / BITRATE, 2),
        "cycle_median_ms": round(float(np.median(ms)), 4),
        "cycle_p95_ms": round(float(np.percentile(ms, 95)), 4),
        "simulated_drives_cpu_percent": round(usage.percent(usage.simulation_s), 2),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="measurement time per rate [s]")
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    parser.add_argument("--can", help="a bus spec to measure on (default: a fresh python-can virtual channel)")
    args = parser.parse_args(argv)
    for rate in (50.0, 100.0):
        row = run(rate, args.seconds, args.can)
        if args.json:
            print(json.dumps(row), flush=True)
        else:
            print(
                f"{rate:5.0f} Hz: {row['frames_per_s']:7.1f} frames/s, bus load {row['bus_load_percent']:5.2f} % "
                f"of 1 Mbit/s; set_wheel_speeds + read: median {row['cycle_median_ms']:.3f} ms, "
                f"p95 {row['cycle_p95_ms']:.3f} ms; simulated drives {row['simulated_drives_cpu_percent']:.2f} % CPU",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
