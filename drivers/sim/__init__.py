"""Simulated hardware: wheel drives on a CAN bus (the robot plant and the camera are beside).

``SimulatedDrives(bus, node_ids)`` puts simulated drives on a python-can bus (three by default,
one per wheel): maxon EPOS4 nodes (:mod:`drivers.sim.epos`), or, with ``model="cia402"``, generic
CiA 402 drives presenting as their EDS describes them (:mod:`drivers.sim.cia402_drive`; the
models by the robot file's backend names, :data:`MODELS`). It boots them and steps their motors up to the
instant of every frame they receive, the instant it was on the bus (a new target acts from its
arrival, a SYNC samples the motors as they are at the SYNC, however late this process's thread
hands the frame over, and on a virtual bus its answer is stamped at that instant), of every
read of their true positions, and of every host heartbeat deadline, with a clock thread for the
time between: the world does not wait for the thread that simulates it (after a stall of the
machine, the first thread to run may be the one that reads). Each step is the motion's closed
form (the ramps and the motor's lag, :func:`drivers.sim.cia402_drive.lagged_ramp`), so however
the time is cut, the physics does not depend on who stepped. The driver
(:mod:`drivers.wheel_drives`' backend of the same name) talks to them over the bus exactly as it would to real drives;
two python-can ``virtual`` buses on the same channel see each other's frames.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import can
import numpy as np

from drivers.kinematics import WheelGearing
from drivers.sim.battery import SimulatedBattery
from drivers.sim.cia402_drive import GENERIC_EDS, MotorSettings, SimulatedCia402Drive, SimulatedNetwork
from drivers.sim.epos import DEFAULT_DCF, SimulatedEpos

log = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_DCF", "FRAME_STEP_S", "GENERIC_EDS", "MODELS", "MotorSettings", "SimulatedCia402Drive",
    "SimulatedDrives", "SimulatedEpos", "motors_of",
]  # fmt: skip

MODELS = {"epos4": DEFAULT_DCF, "cia402": GENERIC_EDS}
"""The simulated drive models by the backend names of :data:`drivers.wheel_drives.BACKENDS`, each
with the dictionary it presents unless it is given another."""


MAX_STEP_S = 1.0  # longest motor step [s]: longer gaps are a stopped simulation, not a slow one
FRAME_STEP_S = 0.0002  # a frame this soon after the last step does not step again (a burst of RxPDOs) [s]
# A frame's timestamp (wall clock, as python-can's buses stamp them) older than this, or in the
# future, is none to trust (a wall clock stepped between sending and handling, a bus that
# stamps nothing): the frame then acts at the instant it is handled [s].
FRAME_AGE_LIMIT_S = MAX_STEP_S


class SimulatedDrives:
    """Three (or any number of) simulated drives on ``bus``.

    Args:
        bus: the python-can bus the drives sit on (not closed by :meth:`close`: the caller owns it).
        node_ids: CANopen node ids.
        motor: encoder resolution, motor lag, max system speed, speed measurement noise.
        clock_period: the longest the motors go unstepped when no frame comes and nothing reads
            them [s] (the clock thread wakes this often, and at every host heartbeat deadline).
            Every frame and every read steps them anyway, so a SYNC samples the motors at the
            SYNC and a new target acts from its frame's arrival.
        seed: seed of the random faults (dropped frames, encoder noise).
        battery: the pack all the drives run on (:mod:`drivers.sim.battery`); its voltage sags
            as their motors turn, and :meth:`set_supply` makes it low.
        model: a key of :data:`MODELS`: "epos4" (maxon's) or "cia402" (a generic drive).
        dcf: the dictionary the drives present (default: the model's own).
        velocity_unit: (model "cia402") what its velocities count in
            (:data:`drivers.cia402_settings.VELOCITY_UNITS`); the EPOS4 counts in rpm.
    """

    def __init__(
        self,
        bus: can.BusABC,
        node_ids: Sequence[int] = (1, 2, 3),
        *,
        motor: MotorSettings | Sequence[MotorSettings] | None = None,
        clock_period: float = 0.02,
        seed: int = 0,
        dcf: Path | None = None,
        battery: SimulatedBattery | None = None,
        model: str = "epos4",
        velocity_unit: str = "increments_per_s",
    ) -> None:
        if model not in MODELS:
            raise ValueError(f"no simulated drive model {model!r}; there are {', '.join(MODELS)}")
        dictionary = Path(dcf) if dcf is not None else MODELS[model]
        self.bus = bus
        self.battery = battery or SimulatedBattery()
        self.clock_period = clock_period
        self._rng = np.random.default_rng(seed)
        self.network = SimulatedNetwork(bus, self._passes, self._step_for_frame, self._sampled_at)
        self.network.NOTIFIER_CYCLE = 0.1
        motors = _motors(motor, len(node_ids))
        self.model = model
        self.nodes: dict[int, SimulatedCia402Drive] = {}
        for i, node_id in enumerate(node_ids):
            kind = SimulatedEpos if model == "epos4" else SimulatedCia402Drive
            self.nodes[node_id] = kind(
                self.network, node_id, motors[i], self._rng, dictionary, self._supply_voltage, velocity_unit
            )
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._step_lock = threading.Lock()
        self._stepped_at = 0.0  # time.monotonic() of the motors' last step
        self._threads: set[threading.Thread] = set()  # those start() made
        # python-can's name for the thread of a cyclic send (canopen's heartbeat producer).
        self._heartbeat_thread_names = {f"Cyclic send task for 0x{0x700 + node:X}" for node in self.nodes}

    def _passes(self, can_id: int) -> bool:
        node = self.nodes.get(can_id & 0x7F)
        return node.passes(can_id) if node is not None else True

    def start(self) -> SimulatedDrives:
        """Power on: the drives boot (boot-up messages) and their motors start being simulated."""
        if self._thread is not None:
            return self
        before = set(threading.enumerate())
        self.network.connect()  # its bus notifier's thread, which handles every frame received
        for node in self.nodes.values():
            node.boot()
        self._stop.clear()
        self._stepped_at = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="simulated-drives", daemon=True)
        self._thread.start()
        self._threads = set(threading.enumerate()) - before
        return self

    def owns_thread(self, thread: threading.Thread) -> bool:
        """Whether ``thread`` is the drives' (their motors' clock, their bus notifier, and their
        heartbeat producers, which start once the host configures them): for CPU accounting."""
        return thread in self._threads or thread.name in self._heartbeat_thread_names

    def _run(self) -> None:
        while not self._stop.wait(self._until_next_step()):
            self._step_to_now()

    def _until_next_step(self) -> float:
        """Seconds until the clock must step: ``clock_period``, or sooner at a host heartbeat
        deadline (just after it, so that the step finds it passed)."""
        wait = self.clock_period
        now = time.monotonic()
        for node in self.nodes.values():
            deadline = node.host_deadline()
            if deadline is not None:
                wait = min(wait, max(deadline - now, 0.0) + 1e-4)
        return wait

    def _step_for_frame(self, timestamp: float) -> None:
        """Before a received frame is handled: the motors up to the instant it was on the bus
        (its ``timestamp``: wall clock [s]), unless they were stepped within FRAME_STEP_S of
        it (the RxPDOs of a cycle, sent together, step once). A frame older than the motors'
        last step acts from that step."""
        now = time.monotonic()
        age = time.time() - timestamp
        instant = now - age if 0.0 <= age <= FRAME_AGE_LIMIT_S else now
        if instant - self._stepped_at >= FRAME_STEP_S:
            self._step_to(instant)

    def _sampled_at(self) -> float:
        """The instant the motors' state is of: their last step, on the wall clock [s] that frames
        are stamped by (a SYNC handled late samples them as they were at the SYNC)."""
        return time.time() - (time.monotonic() - self._stepped_at)

    def _step_to_now(self) -> None:
        """Step the motors from their last step to now (any thread, one at a time)."""
        self._step_to(time.monotonic())

    def _step_to(self, instant: float) -> None:
        """Step the motors from their last step to monotonic ``instant`` [s], if it is later
        (:meth:`SimulatedEpos.advance`: the motion's closed form over the gap)."""
        with self._step_lock:
            # A late wake-up (a stall of the whole machine) is time the motors ran through; only
            # a stop of the process itself (SIGSTOP, a debugger) is cut to MAX_STEP_S.
            gap = min(instant - self._stepped_at, MAX_STEP_S)
            if gap <= 0.0:
                return
            self._stepped_at = instant
            for node in self.nodes.values():
                try:
                    node.advance(gap, instant)
                except Exception:  # a bug in the simulation must not die silently
                    log.exception("simulated drive node %d: step failed", node.node_id)

    def close(self) -> None:
        """Power off: stop the motors' simulation, heartbeats and bus listening."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        for node in self.nodes.values():
            node.node.nmt.stop_heartbeat()
        if self.network.notifier is not None:
            self.network.notifier.stop(1.0)
            self.network.notifier = None

    def __enter__(self) -> SimulatedDrives:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- what the robot plant needs -------------------------------------------------------------
    def motor_positions(self) -> list[float]:
        """True motor positions [increments] at this instant, before encoder faults, in node order."""
        if self._thread is not None:
            self._step_to_now()
        return [node.position for node in self.nodes.values()]

    def motor_velocities(self) -> np.ndarray:
        """True motor speeds [rpm], in node order."""
        return np.array([node.velocity_rpm for node in self.nodes.values()])

    def _supply_voltage(self) -> float:
        return self.battery.voltage(node.velocity_rpm for node in self.nodes.values())

    # -- fault injection ---------------------------------------------------------------------------
    def set_supply(self, volts: float) -> None:
        """The battery's open-circuit voltage [V]: a low value is a flat battery."""
        self.battery.set_open_circuit(volts)

    def inject_error(self, node_id: int, code: int, persistent: bool = False) -> None:
        """Error ``code`` on ``node_id``, with the drive's reaction (its table: maxon's, or CiA 301's classes);
        ``persistent`` keeps its cause until :meth:`clear_error` (fault resets fail until then)."""
        self.nodes[node_id].inject_error(code, persistent)

    def clear_error(self, node_id: int) -> None:
        self.nodes[node_id].clear_error()

    def inject_overcurrent(self, node_id: int, persistent: bool = False) -> None:
        """Overcurrent on ``node_id`` (0x2310): the power stage switches off, the motor coasts."""
        self.inject_error(node_id, 0x2310, persistent)

    def clear_overcurrent(self, node_id: int) -> None:
        self.clear_error(node_id)

    def drop_tpdos(self, node_id: int, dropped: bool = True) -> None:
        """``node_id`` stops sending its TxPDOs (its heartbeat and SDO answers go on)."""
        self.nodes[node_id].tpdos_dropped = dropped

    def silence(self, node_id: int) -> None:
        """``node_id`` stops sending anything (heartbeat, SDO answers, PDOs), as if unplugged."""
        node = self.nodes[node_id]
        node.silent = True
        node.node.nmt.stop_heartbeat()

    def drop_frames(self, node_id: int, probability: float) -> None:
        """Each frame ``node_id`` sends is lost with ``probability``."""
        self.nodes[node_id].drop_probability = float(probability)

    def set_encoder_noise(self, node_id: int, std_increments: float) -> None:
        """Gaussian noise on the position ``node_id`` reports [increments]."""
        self.nodes[node_id].encoder_noise = float(std_increments)

    def swap_drives(self, first: int, second: int) -> None:
        """The drives at two node ids swapped (wrong node id set, or mounted on each other's
        wheel): each now answers with the other's serial number."""
        a, b = self.nodes[first], self.nodes[second]
        a.serial_number, b.serial_number = b.serial_number, a.serial_number

    def set_encoder_resolution(self, node_id: int, counts_per_turn: int) -> None:
        """The encoder of ``node_id`` has ``counts_per_turn`` increments per motor turn."""
        self.nodes[node_id].set_motor(encoder_counts_per_turn=counts_per_turn)

    def invert_encoder(self, node_id: int, inverted: bool = True) -> None:
        """The encoder of ``node_id`` wired the wrong way round: position and velocity negated."""
        self.nodes[node_id].encoder_inverted = inverted


def _motors(motor: MotorSettings | Sequence[MotorSettings] | None, count: int) -> list[MotorSettings]:
    """One motor per node: ``motor`` for every node, or one each."""
    if motor is None or isinstance(motor, MotorSettings):
        return [motor or MotorSettings()] * count
    if len(motor) != count:
        raise ValueError(f"one motor per node: {count} nodes, {len(motor)} motors")
    return list(motor)


def motors_of(gearing: WheelGearing) -> list[MotorSettings]:
    """The simulated motors of a drive train: each wheel's encoder resolution."""
    return [MotorSettings(encoder_counts_per_turn=counts) for counts in gearing.encoder_counts]
