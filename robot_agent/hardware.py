"""A robot's hardware, real or simulated, assembled in one place and chosen once (``--sim``).

:class:`Hardware` is what the agent's loop uses: the CAN bus and the EPOS drives on it, the
camera, and :meth:`Hardware.tick`, called once per cycle. Real hardware (:func:`real_hardware`):
SocketCAN (the robot file's ``[drives] can``) and its camera (``[camera] source``); ``tick`` does nothing.
Simulated hardware (:class:`SimulatedHardware`): a python-can virtual bus with strict simulated
EPOS4 drives (:mod:`drivers.sim`), a rigid-body robot moved by those drives, and the simulated
omnidirectional camera rendering from its true pose; ``true_pose`` steps the robot (once per
cycle, at the instant the run log stamps), and ``tick`` fires the world's own scheduled faults
(``--sim-fault``), counted from the first cycle the robot may move.
Hardware in the loop (:class:`HilHardware`, ``--hil``): the robot file's CAN interface and the
drives on it (real drives on a bench, or ``python -m drivers.sim`` in a process of its own), with
a simulated body moved by what the drives' encoders report and the simulated camera.
The agent's code is the same for all three: it cannot move the simulated robot except through CAN.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import can

from drivers.camera import FrameSource
from drivers.cameras import open_camera
from drivers.can_bus import open_bus
from drivers.wheel_drives import WheelDrives, open_wheel_drives
from robot_agent.config.robot import RobotConfig

if TYPE_CHECKING:  # the simulation is imported only where it is built: a robot never loads it
    from drivers.sim import SimulatedDrives
    from drivers.sim.plant import SimulatedRobot

log = logging.getLogger("omni-agent")

SIMULATED_CAMERA_THREAD = "sim camera"

Fault = tuple[float, str, float]  # (seconds after the robot first may move, kind, node, outage or step [s])


@dataclass
class Hardware:
    """The bus, the drives and the camera of one robot, plus what closes them (in order)."""

    bus: can.BusABC
    bank: WheelDrives
    camera: FrameSource
    closers: list[Callable[[], object]] = field(default_factory=list)
    # Set while the simulated world keeps the leader's plans from this robot (a cut radio link);
    # never on a robot.
    plans_cut: threading.Event = field(default_factory=threading.Event)
    # The simulated world's faults fired so far, (kind, value), for the run log; never on a robot.
    injected: list[tuple[str, float]] = field(default_factory=list)
    # Steps this robot's local clock by the given seconds (set by the agent in simulation).
    clock_step: Callable[[float], None] | None = None
    # CPU seconds of the loop's thread spent stepping a simulated body (see simulation_on_agent).
    _body_cpu_s: float = field(default=0.0, init=False)

    def tick(self, now: float, may_move: bool) -> None:
        """Once per cycle, before the drives are read (monotonic ``now`` [s])."""

    def true_pose(self) -> tuple[float, float, float] | None:
        """The robot's true pose now, where the hardware knows it (simulation), for the run log:
        the simulated body is moved up to this instant by its wheels' turns so far."""
        return None

    def is_simulation(self, thread: threading.Thread) -> bool:
        """Whether ``thread`` is the simulated hardware's (its CPU time is not the agent's)."""
        return thread.name == SIMULATED_CAMERA_THREAD

    def agent_on_simulation(self) -> float:
        """CPU seconds so far of the agent's own work on the simulated hardware's threads: the
        line extraction of each frame, on the simulated camera's thread (0 on a robot)."""
        return self.camera.processing_s if self.camera.name == SIMULATED_CAMERA_THREAD else 0.0

    def simulation_on_agent(self) -> float:
        """CPU seconds so far of the simulated hardware's work on the agent's threads: stepping
        the simulated body in :meth:`true_pose`, on the loop's thread (0 on a robot)."""
        return self._body_cpu_s

    def _timed_body(self, body_pose: Callable[[], tuple[float, float, float]]) -> tuple[float, float, float]:
        """``body_pose()`` (the simulated body moved up to now), its CPU time on this thread
        counted in :meth:`simulation_on_agent`: what :meth:`true_pose` of a simulated body runs."""
        started = time.thread_time()
        pose = body_pose()
        self._body_cpu_s += time.thread_time() - started
        return pose


def wheel_drives(bus: can.BusABC, config: RobotConfig, **overrides) -> WheelDrives:
    """The robot file's drive backend on ``bus`` with the options of its drive train and
    ``[drives]``, not started yet (``overrides``: options of the backend's own)."""
    drives = config.drives
    options = dict(
        gearing=config.drive.gearing,
        max_wheel_speed=config.drive.max_wheel_speed,
        consumer_timeout_ms=drives.heartbeat_timeout_ms,
        drive_timeout=drives.heartbeat_timeout_ms / 1000.0,
        feedback_timeout=drives.heartbeat_timeout_ms / 1000.0,
        sdo_timeout=drives.sdo_timeout_ms / 1000.0,
        serial_numbers=drives.serial_numbers,
    )
    if drives.dictionary is not None:
        options["dcf"] = drives.dictionary
    if drives.velocity_unit is not None:
        options["velocity_unit"] = drives.velocity_unit
    return open_wheel_drives(drives.backend, bus, drives.node_ids, **{**options, **overrides})


# The simulated drives' clock [s] beside an agent: the host's every frame, every SYNC and every
# read of the plant steps their motors (to the instant), and the clock also wakes at each host
# heartbeat deadline, so between those it only keeps the motors' gaps below drivers.sim's
# MAX_STEP_S. Every 20 ms (drivers.sim's default) it cost about 0.7 % of a core a robot in
# `omni-sim --scenario ten` for steps that a frame made anyway (docs/performance.md).
SIMULATED_DRIVES_CLOCK_S = 0.2


def simulated_drives(bus: can.BusABC, config: RobotConfig) -> SimulatedDrives:
    """Simulated drives of the robot file's kind on ``bus`` (its backend's model, dictionary and
    velocity unit, its motors' encoders), not started: what the agent's --sim, ``omni-doctor
    --sim`` and ``omni-calibrate --sim`` put on their virtual bus."""
    from drivers.sim import SimulatedDrives, motors_of

    drives = config.drives
    return SimulatedDrives(
        bus,
        drives.node_ids,
        motor=motors_of(config.drive.gearing),
        model=drives.backend,
        dcf=drives.dictionary,
        velocity_unit=drives.velocity_unit or "rpm",
        clock_period=SIMULATED_DRIVES_CLOCK_S,
    )


def robot_camera(config: RobotConfig, device: str | None = None) -> FrameSource:
    """The robot file's camera (``[camera] source``: drivers.cameras) at its capture settings,
    not started yet; ``device`` overrides ``[camera] device``. The agent, ``omni-doctor`` and
    ``omni-calibrate`` all open the camera here, so they open it the same way."""
    camera = config.camera
    return open_camera(camera.source, device or camera.device, camera.capture_settings)


def real_hardware(config: RobotConfig, camera_device: str | None = None) -> Hardware:
    """SocketCAN and the camera of the robot file (:func:`robot_camera`; ``camera_device``
    overrides its device)."""
    camera = robot_camera(config, camera_device)
    bus = open_bus(config.drives.can)
    return Hardware(bus, wheel_drives(bus, config), camera, [bus.shutdown])


def _simulated_camera(
    config: RobotConfig, robot_id: int, pose: Callable[[], tuple[float, float, float]], dead: threading.Event
) -> FrameSource:
    """The simulated omnidirectional camera, rendering the field from ``pose()`` at the robot
    file's ``[camera] rate_hz``; no frames while ``dead`` is set. It renders only the pixels its
    frames' processing reads (:meth:`FrameSource.pixels_read`), exactly as the whole frame has them."""
    from drivers.sim.camera import SimulatedCamera

    renderer = SimulatedCamera(config.fleet.field_map, config.camera.camera_model, seed=robot_id)

    def grab():  # only the pixels the agent reads (a fraction of the cost of the whole frame)
        return None if dead.is_set() else renderer.render(pose(), pixels=source.pixels_read())

    source = FrameSource(grab, config.camera.rate_hz, name=SIMULATED_CAMERA_THREAD, captured_at_call=True)
    return source


class SimulatedHardware(Hardware):
    """Simulated drives, robot and camera (see the module docstring)."""

    def __init__(
        self, config: RobotConfig, robot_id: int, start: tuple[float, float, float], faults: tuple[Fault, ...] = ()
    ) -> None:
        from drivers.sim.plant import SimulatedRobot

        spec = f"virtual:omni-{robot_id}-{uuid.uuid4().hex}"
        drive_bus = open_bus(spec)
        self.drives = simulated_drives(drive_bus, config).start()
        self.plant = SimulatedRobot(self.drives, config.drive.kinematics, config.drive.gearing, start)
        self.camera_dead = threading.Event()
        # The camera sees the body where its wheels have brought it by the time of the frame.
        camera = _simulated_camera(config, robot_id, self.plant.step, self.camera_dead)
        bus = open_bus(spec)
        super().__init__(bus, wheel_drives(bus, config), camera, [self.drives.close, drive_bus.shutdown, bus.shutdown])
        self.faults = sorted(faults)
        self._moving_since: float | None = None

    def tick(self, now: float, may_move: bool) -> None:
        if may_move and self._moving_since is None:
            self._moving_since = now
        while self.faults and self._moving_since is not None and now - self._moving_since >= self.faults[0][0]:
            self._inject(*self.faults.pop(0)[1:])

    def true_pose(self) -> tuple[float, float, float]:
        return self._timed_body(self.plant.step)

    def is_simulation(self, thread: threading.Thread) -> bool:
        return self.drives.owns_thread(thread) or super().is_simulation(thread)

    def _inject(self, kind: str, value: float) -> None:
        log.warning("simulation: injecting %s (%g)", kind, value)
        self.injected.append((kind, value))
        if kind == "clock":  # value: the step [s]
            if self.clock_step is not None:
                self.clock_step(value)
        elif kind == "overcurrent":
            self.drives.inject_overcurrent(int(value), persistent=True)
        elif kind == "silence":
            self.drives.silence(int(value))
        elif kind == "supply":  # value: the battery's open-circuit voltage [V]
            self.drives.set_supply(value)
        elif kind in ("camera", "plans"):  # value: the outage [s], 0 for good
            outage = self.camera_dead if kind == "camera" else self.plans_cut
            outage.set()
            if value > 0:
                back = threading.Timer(value, outage.clear)
                back.daemon = True
                back.start()


class HilHardware(Hardware):
    """Hardware in the loop (see the module docstring). The body starts at ``start`` and moves,
    from the first cycle on, by the wheel turns the drives report (their TxPDO positions), so the
    robot goes where the drives really turned it, not where it was told to go."""

    def __init__(self, config: RobotConfig, robot_id: int, start: tuple[float, float, float]) -> None:
        bus = open_bus(config.drives.can)
        bank = wheel_drives(bus, config)
        self._config, self._start = config, start
        self.plant: SimulatedRobot | None = None
        # The camera's thread is the simulation's already: its body steps are not timed again.
        camera = _simulated_camera(config, robot_id, self._body_pose, threading.Event())
        super().__init__(bus, bank, camera, [bus.shutdown])

    def tick(self, now: float, may_move: bool) -> None:
        if self.plant is None:  # the drives' positions are known once the bank has started
            from drivers.sim.plant import SimulatedRobot

            self.plant = SimulatedRobot(
                self.bank, self._config.drive.kinematics, self._config.drive.gearing, self._start
            )

    def true_pose(self) -> tuple[float, float, float]:
        return self._timed_body(self._body_pose)

    def _body_pose(self) -> tuple[float, float, float]:
        return self.plant.step() if self.plant is not None else self._start
