"""The agent: one robot's loop, joining localization, NMPC, the drives and the fleet network.

Assembly from the robot configuration: the hardware, real or simulated, chosen once
(:mod:`robot_agent.hardware`; the simulated world steps itself and fires its own faults from
``hardware.tick``), and the role, leader or follower (:mod:`robot_agent.formation.roles`). The loop reads
sense → decide → act → report and never asks which of either it has.

Each cycle, at the adaptive period δ_k (:mod:`robot_agent.runtime.timing`), is four named steps
with a typed record between them (:mod:`robot_agent.cycle`):
sense (wheel feedback → odometry → localization with the newest frame → the leader's plans and
the operators' commands: :class:`~robot_agent.cycle.Sensed`) → decide (the command latch and
the supervisor: :class:`~robot_agent.safety.supervisor.Decision`, which also says whether to
solve) → act (leader: NMPC / follower: reference from the newest plan, NMPC → wheel speeds
(eq. 7) → CAN: :class:`~robot_agent.cycle.Action`) → publish the plan (only one the robot
drives) → report (state message, run log, systemd's watchdog). Camera frames arrive on their
own thread; the network is never waited for.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Any

import numpy as np
from numpy.typing import NDArray

from comms import topics
from comms.clock import FleetClock, SkewedClock
from comms.messages import MAX_REASON, Command, RobotState
from comms.presence import declare_presence
from comms.publisher import STATE_QOS, Identity, Publisher
from comms.receiver import Receiver
from comms.session import open_session
from drivers.odometry import WheelOdometry
from localization.localizer import Localizer
from robot_agent.config.robot import RobotConfig
from robot_agent.control.manual import ManualMotion
from robot_agent.control.mpc import Solution
from robot_agent.cycle import Action, Carried, Sensed
from robot_agent.formation.roles import ROLES, Role, RoleContext, RoleInputs
from robot_agent.geometry import LEADER, start_pose
from robot_agent.hardware import Fault, Hardware, HilHardware, SimulatedHardware, real_hardware
from robot_agent.runtime.concurrent_localizer import ConcurrentLocalizer
from robot_agent.runtime.cpu_usage import CpuMeter, CpuUsage
from robot_agent.runtime.memory_lock import IdleCollector, freeze_start_up_objects
from robot_agent.runtime.run_log import RunLog
from robot_agent.runtime.sdnotify import Notifier
from robot_agent.runtime.state_schedule import StateSchedule
from robot_agent.runtime.supply_monitor import SupplyMonitor
from robot_agent.runtime.timing import SamplingPeriod
from robot_agent.safety.commands import DRIVE, EMERGENCY_STOP, CommandLatch, CommandPolicy
from robot_agent.safety.hold_file import UNCLEAN_EXIT, HoldFile, carried_over
from robot_agent.safety.proximity import ProximityGuard, ProximitySettings
from robot_agent.safety.supervisor import Decision, Inputs, State, Supervisor, tracking_problem
from robot_agent.safety.supply import SupplyWatch

log = logging.getLogger("omni-agent")

# The least the loop sleeps per cycle, even when it overran [s]. Under the unit's SCHED_FIFO a
# loop that never sleeps keeps its CPU from every thread of equal priority (the CAN notifier that
# receives the drives' PDOs and SDO answers, Zenoh's): on a computer with fewer cores than busy
# threads that starves them. 1 ms is 5 % of the default 20 ms period.
MIN_IDLE_S = 0.001
# How long a stop may go between two steps before systemd's watchdog ends it: the unit's
# TimeoutStopSec (deploy/systemd/omni-agent.service), so a stop that hangs is bounded by that,
# and a slow step of a stop that goes on (a session close on a loaded machine, well past
# WatchdogSec=2s) is not taken for a hung loop. systemd takes it as WATCHDOG_USEC= (since v236).
STOP_WATCHDOG_S = 10.0
# The localizer's spread around a pose an operator gives (x, y [m], θ [rad]), as at the start:
# docs/guide/operations.md says how precisely a robot is put down.
PLACE_SPREAD = (0.02, 0.02, 0.02)
# A robot that was not told where it stands searches this far about its formation place [m], with
# headings this close to the place's [rad]: how it must be put down (docs/guide/operations.md).
SEARCH_RADIUS_M = 1.5
SEARCH_HEADING_RAD = 0.6
WAIT_LOG_S = 30.0  # how often a robot that holds says again that it still does [s]
# The states of each other robot kept until the loop takes them: 6.4 s of a robot's states at
# the fleet's default 10 Hz (a stalled loop finds the newest; the oldest go when the ring is full).
STATES_QUEUED = 64


@dataclass(frozen=True)
class AgentOptions:
    """How the agent runs (from the command line)."""

    role: str  # "leader" or "follower"
    robot_id: int
    sim: bool = False
    hil: bool = False  # the robot file's CAN and drives, a simulated body and camera (robot_agent.hardware)
    log_dir: FilePath | None = None
    duration: float | None = None  # stop cleanly after this many seconds
    start_pose: tuple[float, float, float] | None = None
    clock_offset: float = 0.0  # sim: injected offset of this robot's local clock [s]
    clock_drift: float = 0.0  # sim: injected drift of this robot's local clock (1e-4 = 100 ppm)
    camera_device: str | None = None  # None: the robot file's [camera] device
    sim_faults: tuple[Fault, ...] = ()  # sim: the world's scheduled faults (robot_agent.hardware)
    plan_loss: float = 0.0  # sim followers: probability that a leader plan is dropped
    plan_latency: float = 0.0  # sim followers: extra delay of every leader plan [s]
    start_stopped: bool = False  # hold still until the start command (omni-fleet start)
    state_dir: FilePath | None = None  # where a stop is kept across restarts (robot_agent.safety.hold_file)
    search: bool = False  # not told where it stands: the localization searches about the formation place


class Agent:
    """One robot; ``run(stop)`` until ``stop`` is set or ``duration`` passes; returns an exit code."""

    def __init__(self, config: RobotConfig, options: AgentOptions) -> None:
        self.config, self.options = config, options
        self.leader = not ROLES[options.role].is_follower
        self.fleet = config.fleet
        self._state_schedule = StateSchedule(config.fleet.network.state_rate)
        self.kinematics = config.drive.kinematics
        # Its formation start pose: where the localization searches, and where home is.
        self._home = self._default_start()
        start = options.start_pose or self._home
        if options.sim:
            self.hardware: Hardware = SimulatedHardware(config, options.robot_id, start, options.sim_faults)
        elif options.hil:
            self.hardware = HilHardware(config, options.robot_id, start)
        else:
            self.hardware = real_hardware(config, options.camera_device)
        self._closers: list[Callable[[], object]] = list(self.hardware.closers)
        self.bank, self.camera = self.hardware.bank, self.hardware.camera
        field = self.fleet.field_map
        camera_model = config.camera.camera_model
        self.odometry = WheelOdometry(self.kinematics, start)
        localizer = Localizer(field, camera_model, colors=config.camera.colors, seed=options.robot_id)
        if options.search:
            place = self._home
            log.info(
                "localization: searching %.1f m about the formation place (%.2f m, %.2f m), headings "
                "within %.0f° of %.0f°",
                SEARCH_RADIUS_M, place[0], place[1], math.degrees(SEARCH_HEADING_RAD), math.degrees(place[2]),
            )  # fmt: skip
            localizer.initialize_global(place[:2], SEARCH_RADIUS_M, (place[2], SEARCH_HEADING_RAD))
        else:
            localizer.initialize(start, PLACE_SPREAD)
        # Each frame is used on the camera's thread as it arrives (lines, then the particles'
        # weights); the loop moves the particles by odometry and reads the estimate.
        self.localizer = ConcurrentLocalizer(localizer)
        self.camera.process_with(self.localizer.on_frame, reads=self.localizer.pixels_read)
        self.sampling = SamplingPeriod(config.sampling)
        network = self.fleet.network
        self.hold = HoldFile(options.state_dir) if options.state_dir is not None else None
        self._carried = self.hold.read() if self.hold is not None else None
        if self.hold is None:
            log.warning("no state directory (--state-dir): a stop or a crash will not hold the next start")
        elif self._carried is not None:
            log.warning("the last run left this robot held (%s): it moves after an operator's resume", self._carried)
        self.identity = Identity.new(self.fleet.name, options.robot_id)
        self.commands = CommandLatch(
            CommandPolicy.of(network.operators, network.command_max_age, network.max_future),
            options.robot_id,
            self.identity.incarnation,
            options.start_stopped,
            held=carried_over(self._carried),
        )
        self.supply = SupplyWatch(config.drives.supply)
        self.manual = ManualMotion()  # an operator's drive or home of the held robot
        self._supply_monitor: SupplyMonitor | None = None  # from the drives' start on
        self._exit_reason = ""
        self.notifier = Notifier()
        stepped = any(kind == "clock" for _, kind, _ in options.sim_faults)
        skewed = options.sim and (options.clock_offset or options.clock_drift or stepped)
        local = SkewedClock(offset=options.clock_offset, drift=options.clock_drift) if skewed else None
        if local is not None:
            self.hardware.clock_step = local.step
        self.clock = FleetClock(local)
        self._faults_logged = 0  # of hardware.injected
        self.proximity = ProximityGuard(
            options.robot_id, ProximitySettings(self.fleet.limits.robot_radius, self.fleet.limits.clearance)
        )
        self.session = open_session(config.comms)
        self._closers.insert(0, self.session.close)
        context = RoleContext(options.state_dir, options.plan_loss, options.plan_latency, self.hardware.plans_cut)
        self.role: Role = ROLES[options.role].build(config, self.identity, self.clock, start, context)
        self.supervisor = Supervisor(is_follower=self.role.is_follower, settings=config.supervisor)
        self._received: list[tuple[Command, float]] = []  # commands for this robot, with arrival time
        self._received_lock = threading.Lock()
        self._log_file: RunLog | None = None
        self._wait_logged = -math.inf  # monotonic time of the last line about this state [s]
        self._role_inputs = RoleInputs(clock_synchronized=False, leader_plan_fresh=False, leader_problem=None)

    def _default_start(self) -> tuple[float, float, float]:
        """On the path at s = 0 for the leader, at the follower's formation place otherwise."""
        robot = LEADER if self.leader else self.options.robot_id
        return start_pose(self.fleet.path, self.fleet.formation, robot)

    # -- network --------------------------------------------------------------------------------
    def _connect(self, stop: threading.Event) -> bool:
        fleet, me, network = self.fleet.name, self.options.robot_id, self.fleet.network
        if not self.role.connect(self.session, stop, self._closers):
            return False
        stamp = self.clock.time
        self._states = Publisher(
            self.session, topics.robot_state(fleet, me), RobotState, self.identity, stamp, STATE_QOS
        )
        self._operator_commands = Receiver(
            self.session, topics.command(fleet), Command, fleet, on_message=self._on_command, senders=network.operators
        )
        self._emergency_stops = Receiver(
            self.session, topics.emergency_stop(fleet), Command, fleet, on_message=self._on_emergency_stop,
            unordered=lambda _: True,
        )  # fmt: skip
        # Every other robot's state: the proximity guard's (a robot that stands is an obstacle)
        # and the role's (the leader waits for its followers); the loop takes them each cycle.
        self._neighbours = [
            Receiver(
                self.session, topics.robot_state(fleet, robot), RobotState, fleet, senders={robot},
                queued=STATES_QUEUED,
            )
            for robot in (LEADER, *self.fleet.formation.followers)
            if robot != me
        ]  # fmt: skip
        self._states_taken = (time.monotonic(), self.clock.time())
        self._alive = declare_presence(self.session, fleet, me)
        self._closers.insert(0, self._alive.undeclare)
        return True

    def _take_states(self) -> None:
        """The loop's thread: the other robots' states that came since the last cycle's take,
        each counted as heard at that take (monotonic and fleet time), the earliest it can have
        come."""
        heard, heard_fleet = self._states_taken
        self._states_taken = (time.monotonic(), self.clock.time())
        for receiver in self._neighbours:
            for state in receiver.take():
                self.proximity.offer(state, heard)
                self.role.heard(state, heard_fleet)

    def _on_command(self, command: Command) -> None:
        """Network thread: a command for this robot is kept, with this robot's fleet time, for
        the next cycle (robot_agent.safety.commands decides what it does)."""
        if command.target in (-1, self.options.robot_id):
            with self._received_lock:
                self._received.append((command, self.clock.time()))

    def _on_emergency_stop(self, command: Command) -> None:
        if command.action == EMERGENCY_STOP:
            self._on_command(command)
        else:  # a stop or resume there would bypass the operators' topic (and its access control)
            self.commands.refused["not an emergency stop on the emergency-stop topic"] += 1

    def _take_commands(self) -> list[tuple[Command, float]]:
        with self._received_lock:
            received, self._received = self._received, []
        return received

    # -- the loop -------------------------------------------------------------------------------
    def run(self, stop: threading.Event) -> int:
        """The control loop; 0 after a clean stop, 1 after a fault that stopped the robot."""
        if self.options.log_dir is not None:
            self._log_file = RunLog(self.options.log_dir, self.options.robot_id)
        started = time.monotonic()
        if self.hold is not None:  # from here until a clean exit, a restart finds a reason to hold
            self.hold.write(self._carried or UNCLEAN_EXIT)
        try:
            self.camera.start()
            self._closers.insert(0, self.camera.close)
            if not self._connect(stop):
                self._leave_hold(self._carried)  # nothing moved: as the last run left it
                return 1
            frozen, full_collection = freeze_start_up_objects()
            log.info(
                "garbage collector: %d start-up objects frozen (a full collection of them took %.0f ms)",
                frozen,
                full_collection * 1e3,
            )
            # The drives last, right before the loop: from here on only the loop's own heartbeat
            # keeps them enabled (a follower may wait seconds above for the fleet clock).
            self.bank.start()
            self._supply_monitor = SupplyMonitor(self.bank.supply_voltage).start()
            self.odometry.reset(self.odometry.pose, self.bank.read().angles)
            meter = CpuMeter(
                self.hardware.is_simulation, self.hardware.agent_on_simulation, self.hardware.simulation_on_agent
            )
            with IdleCollector() as collector:
                try:
                    exit_code = self._loop(stop, started, collector)
                finally:
                    self.localizer.loop_ended()  # no more frames' work beside the shutdown
            self.notifier.notify(WATCHDOG="1")
            self._report_cpu(meter.usage())
            # A clean stop with no stop in force is the only exit after which the next start runs.
            self._leave_hold(f"fault: {self._exit_reason}" if exit_code else self.commands.reason)
        finally:
            self._shutdown()
        return exit_code

    def _report_cpu(self, usage: CpuUsage) -> None:
        """The loop's CPU time: logged, and with --log-dir kept in ``robot<N>.cpu.json``."""
        log.info("%s", usage.summary())
        if self.options.log_dir is not None:
            path = self.options.log_dir / f"robot{self.options.robot_id}.cpu.json"
            try:
                path.write_text(json.dumps(usage.as_dict(), indent=1) + "\n")
            except OSError as exc:
                log.warning("CPU figures not written: %s", exc)

    def _leave_hold(self, reason: str | None) -> None:
        if self.hold is None:
            return
        if reason:
            self.hold.write(reason)
        else:
            self.hold.clear()

    def _loop(self, stop: threading.Event, started: float, collector: IdleCollector) -> int:
        """Cycles of sense → decide → act → report until the supervisor stops the robot."""
        carried = Carried()
        while True:
            sensed = self._sense(carried)
            timed_out = self.options.duration is not None and sensed.start - started >= self.options.duration
            decision = self._decide(sensed, carried, shutdown=stop.is_set() or timed_out)
            if decision.state in (State.STOPPING, State.FAULT):
                return self._stop_driving(sensed, decision)
            action = self._act(sensed, decision, carried)
            if action.applied and action.solution is not None:
                # Only a plan the robot drives goes out: a leader holding on its NMPC publishes
                # none, and its followers wait for it as in any other hold of the leader.
                self.role.publish(action.solution, sensed.pose, sensed.period, sensed.now)
            self._report(sensed, decision, action, carried)
            self._pace(sensed, carried, collector)

    def _sense(self, carried: Carried) -> Sensed:
        """The sense step: the simulated world's tick, the drives' feedback and odometry, the
        newest frame's localization, the leader's plans and the operators' commands received."""
        start = time.monotonic()
        gap = start - carried.start if carried.start is not None else 0.0
        carried.start = start
        phases = {"comms": carried.telemetry_s}
        period = self.sampling.period
        self.hardware.tick(start, carried.may_move)
        mark = time.monotonic()
        feedback = self.bank.read()
        step = self.odometry.update(feedback.angles)
        self.localizer.predict(step.displacement, stamp=time.monotonic())
        phases["odometry"] = time.monotonic() - mark
        mark = time.monotonic()
        newest = self.camera.latest()  # (FrameResult, capture stamp): used on the camera's thread
        if newest is not None and newest[1] > carried.last_frame:
            carried.last_frame = newest[1]
            phases["frame"] = newest[0].work_s  # that frame's work on the camera's thread
        camera_silent = time.monotonic() - carried.last_frame if carried.last_frame > 0.0 else math.inf
        estimate = self.localizer.estimate()
        phases["localization"] = time.monotonic() - mark
        self._take_states()
        self.role.deliver()
        # The simulation's true pose at `now`: the run log pairs them, and a stall between the two
        # (the machine's, or this process's) would show as a formation error.
        true_pose = self.hardware.true_pose()
        now = self.clock.time()
        received = self._take_commands()
        return Sensed(
            start, gap, period, now, feedback, estimate, camera_silent, true_pose, received, phases, step.slip
        )

    def _decide(self, sensed: Sensed, carried: Carried, shutdown: bool) -> Decision:
        """The decide step: the operators' commands latched, then the supervisor's decision on
        everything sensed and on what the last cycle left (its overruns, a blocked command)."""
        self.commands.cycle(sensed.received)
        supply = self.supply.check(self.supply_voltage)
        if supply.warning is not None:
            log.warning("%s", supply.warning)
        if supply.hold is not None:
            self.commands.hold_for(supply.hold)
        self._take_motion(sensed.start)
        commanded_stop = self.commands.reason
        if self.commands.resumed:
            self.role.operator_resumed()
        if self.commands.placed is not None:
            x, y, theta = self.commands.placed
            log.warning("placed by an operator at (%.3f m, %.3f m, %.1f°)", x, y, math.degrees(theta))
            self.localizer.place(self.commands.placed, PLACE_SPREAD)
        if self.hold is not None:
            self.hold.write(commanded_stop or UNCLEAN_EXIT)
        role = self._role_inputs = self.role.inputs(sensed.now)
        feedback = sensed.feedback
        decision = self.supervisor.update(
            Inputs(
                clock_synchronized=role.clock_synchronized,
                leader_plan_fresh=role.leader_plan_fresh,
                leader_problem=role.leader_problem,
                localization_confident=sensed.estimate.confidence >= self.config.supervisor.min_confidence,
                camera_silent_s=sensed.camera_silent_s,
                drive_fault="; ".join(f.message for f in feedback.faults) or None,
                nmpc_unable=carried.unable,
                command_blocked=carried.blocked,
                overrun_streak=carried.overruns,
                cycle_gap_s=sensed.gap_s,
                shutdown_requested=shutdown,
                commanded_stop=commanded_stop,
                operator_motion=self.manual.kind,
            )
        )
        if decision.transition is not None:
            log.info("state %s -> %s (%s)", decision.transition.previous.value, decision.state.value, decision.reason)
            self.notifier.notify(STATUS=decision.state.value)
            self._wait_logged = sensed.start
        elif not decision.may_move and sensed.start - self._wait_logged >= WAIT_LOG_S:
            # A wait for a peer (the leader's clock or plans, the followers, the start command)
            # goes on as long as the peer is late; the journal says now and then that it still does.
            log.info("still %s (%s)", decision.state.value, decision.reason)
            self._wait_logged = sensed.start
        carried.may_move = decision.may_move
        return decision

    def _take_motion(self, now: float) -> None:
        """An operator's drive or home taken this cycle starts (or renews) the motion; any stop,
        resume or hold of the robot's own ends one under way."""
        if self.commands.changed:
            self.manual.cancel()
        moved = self.commands.moved
        if moved is None:
            return
        if moved.action == DRIVE and moved.velocity is not None:
            self.manual.drive(moved.velocity, now)
        elif moved.action != DRIVE:
            goal, final = (moved.pose, False) if moved.pose is not None else (self._home, True)
            if self.manual.kind != "home" or self.manual.final != final:
                x, y, theta = goal
                to = "the start pose" if final else "a waypoint"
                log.warning("home: to %s (%.3f m, %.3f m, %.1f°)", to, x, y, math.degrees(theta))
                self.manual.home(goal, final)

    def _stop_driving(self, sensed: Sensed, decision: Decision) -> int:
        """The supervisor stops the robot: quick stop, and one last state so that the others hear
        at once that it stops (the leader waits, the robot behind keeps clear of it), not only when
        its states stop coming (the run log's last row stays the last cycle that ran). 1 after a
        fault, else 0."""
        self._exit_reason = decision.reason
        self.bank.quick_stop()
        self.notifier.notify(WATCHDOG="1")  # each step of the stop feeds the watchdog from here
        pose = sensed.pose
        self._publish_state(
            sensed.now, sensed.estimate, pose, (0.0, 0.0, 0.0), decision, None, time.monotonic() - sensed.start, 0.0
        )
        return 1 if decision.state is State.FAULT else 0

    def _act(self, sensed: Sensed, decision: Decision, carried: Carried) -> Action:
        """The act step: the NMPC solved when the supervisor says so, its command checked (it may
        not close on a robot that stands, nor set off too far from the reference), or in the state
        ``manual`` an operator's motion instead; eq. 7, and the wheels' setpoints sent (zeros
        unless applied)."""
        phases: dict[str, float] = {}
        wheels = np.zeros(len(self.bank.node_ids))
        solution, blocked, applied, unable, manual = None, None, False, carried.unable, None
        if decision.state is State.MANUAL:
            wheels, blocked, manual = self._manual_wheels(sensed, wheels)
            unable = False
        elif decision.solve:
            mark = time.monotonic()
            solution = self.role.control(sensed.pose, sensed.period, sensed.now)
            phases["nmpc"] = time.monotonic() - mark
            unable = solution is not None and solution.unable_to_control
            if solution is not None and not unable:
                blocked = self._blocked(sensed.pose, solution, setting_off=not carried.drove)
                applied = decision.may_move and blocked is None
                if applied:
                    wheels = self.kinematics.wheel_speeds(*solution.command)
        if not decision.may_move:
            self.role.idle(sensed.now)
        mark = time.monotonic()
        self.bank.set_wheel_speeds(wheels, sync=False)
        phases["can"] = time.monotonic() - mark
        carried.drove, carried.unable = applied, unable
        # An operator's motion blocked by the proximity guard is no blocked NMPC command.
        carried.blocked = None if decision.state is State.MANUAL else blocked
        return Action(wheels, solution, applied, blocked, unable, phases, manual=manual)

    def _manual_wheels(self, sensed: Sensed, zeros: NDArray) -> tuple[NDArray, str | None, tuple | None]:
        """An operator's motion (robot_agent.control.manual) this cycle: (the wheel speeds, why
        its velocity was blocked, the velocity sent): its velocity through eq. 7 unless it closes
        on a robot that stands; the NMPC rests and the leader's virtual vehicle stands."""
        now = time.monotonic()
        velocity = self.manual.command(sensed.pose, now)
        if self.manual.arrived and self.manual.final:
            log.warning("home: at the start pose, held for the start")
            self.role.homed(sensed.pose)
        elif self.manual.arrived:
            log.info("home: at the waypoint")
        if velocity is None:
            return zeros, None, None
        blocked = self.proximity.blocks(sensed.pose, velocity, now)
        if blocked is not None:
            return zeros, blocked, None
        return self.kinematics.wheel_speeds(*velocity), None, velocity

    def _report(self, sensed: Sensed, decision: Decision, action: Action, carried: Carried) -> None:
        """The report step: the state message when due, the run-log row, and systemd: READY once
        the loop runs (drives enabled, network up, clock synchronized; a follower may still be
        waiting for its leader: STATUS says so), then WATCHDOG after every completed cycle,
        whatever the state: holding is healthy, a hung loop (a blocked bus, a solver that never
        returns) is not."""
        mark = time.monotonic()
        self._telemetry(sensed, decision, action, time.monotonic() - sensed.start)
        carried.telemetry_s = time.monotonic() - mark
        self.notifier.notify(WATCHDOG="1", **({} if carried.ready else {"READY": "1"}))
        carried.ready = True

    def _pace(self, sensed: Sensed, carried: Carried, collector: IdleCollector) -> None:
        """The cycle's end: its duration to the adaptive period, the SYNC, the garbage, the sleep."""
        duration = time.monotonic() - sensed.start
        carried.overruns = carried.overruns + 1 if duration > sensed.period else 0
        self.sampling.record(duration)
        # The SYNC after the cycle's work: the drives' TxPDOs, and this process's handling of
        # them, come while the loop idles (the setpoints above acted on arrival).
        self.bank.sync()
        collector.collect()  # the loop's garbage, in the time it would sleep
        wake = max(time.monotonic() + MIN_IDLE_S, sensed.start + self.sampling.period)
        self.localizer.loop_idle(until=wake)  # the camera's thread works on frames meanwhile
        time.sleep(max(0.0, wake - time.monotonic()))
        self.localizer.loop_busy()

    def _blocked(self, pose: tuple[float, float, float], solution: Solution, setting_off: bool) -> str | None:
        """Why this cycle's command may not be applied (supervisor.Inputs.command_blocked): it
        closes on a robot that stands, or the robot sets off too far from its reference."""
        blocked = self.proximity.blocks(pose, solution.command, time.monotonic())
        if blocked is None and setting_off:
            blocked = tracking_problem(math.hypot(*solution.errors[0][:2]), self.config.supervisor)
        return blocked

    @property
    def supply_voltage(self) -> float | None:
        """The drives' newest supply voltage [V] (None: not read yet, or no drive answered)."""
        return self._supply_monitor.volts if self._supply_monitor is not None else None

    def _publish_state(self, now, estimate, reference_pose, errors, decision, solution, cycle_s, solve_ms) -> None:
        """This cycle's state message (:class:`comms.messages.RobotState`), stamped ``now``."""
        self._states.put(
            stamp=now,
            role=self.options.role,
            pose=estimate.pose,
            reference=reference_pose,
            errors=errors,
            confidence=float(min(max(estimate.confidence, 0.0), 1.0)),
            cycle_ms=cycle_s * 1e3,
            solve_ms=solve_ms,
            solver_status=solution.stats.status if solution is not None else "idle",
            fallbacks=solution.stats.fallbacks if solution is not None else 0,
            safety_state=decision.state.value,
            latch=self.commands.latch,
            ran=self.supervisor.has_run,
            clock_synchronized=self._role_inputs.clock_synchronized,
            held_for=(self.commands.reason or "")[:MAX_REASON],
            supply_voltage=self.supply_voltage,
            motion=self.manual.kind or "",
        )

    def _telemetry(self, sensed: Sensed, decision: Decision, action: Action, cycle_s: float) -> None:
        """Publish the robot state when due (:mod:`robot_agent.runtime.state_schedule`); with
        --log-dir, one run-log row (``true``: the simulation's pose at ``t``, or None;
        ``wheel_setpoints``: those sent this cycle [rad/s]; ``wheel_slip_mm``: on more than three
        wheels, what of their turns no rigid motion explains [mm]; ``operator_command``: the commands
        acted on this cycle, if any)."""
        solution, estimate, now = action.solution, sensed.estimate, sensed.now
        reference = self.role.reference
        errors = tuple(float(v) for v in solution.errors[0]) if solution is not None else (0.0, 0.0, 0.0)
        solve_ms = solution.stats.solve_time_s * 1e3 if solution is not None else 0.0
        reference_pose = reference if all(math.isfinite(v) for v in reference) else estimate.pose
        if self._state_schedule.due(time.monotonic(), decision.state.value):
            self._publish_state(now, estimate, reference_pose, errors, decision, solution, cycle_s, solve_ms)
        if self._log_file is not None:
            true_pose = sensed.true_pose
            row: dict[str, Any] = {
                "t": now,
                "state": decision.state.value,
                "estimate": list(estimate.pose),
                "confidence": estimate.confidence,
                "true": list(true_pose) if true_pose is not None else None,
                "cycle_ms": cycle_s * 1e3,
                "solve_ms": solve_ms,
                "dt": self.sampling.period,
                "phases_ms": {name: value * 1e3 for name, value in {**sensed.phases, **action.phases}.items()},
                "wheel_setpoints": [float(v) for v in action.wheels],
                "supply_v": self.supply_voltage,
            }
            if self.kinematics.count > 3:  # wheels that disagree with each other slip
                row["wheel_slip_mm"] = sensed.wheel_slip * 1e3
            if sensed.operator_command is not None:
                row["operator_command"] = sensed.operator_command
            if action.manual is not None:
                row["manual_command"] = [float(v) for v in action.manual]
            if solution is not None:
                row["command"] = [float(v) for v in solution.command]
                row["errors"] = list(errors)
                row["reference_velocity"] = list(self.role.reference_velocity)
            self.role.log_fields(row, solution)
            if len(self.hardware.injected) > self._faults_logged:  # the simulated world's, this cycle
                row["sim_faults"] = [kind for kind, _ in self.hardware.injected[self._faults_logged :]]
                self._faults_logged = len(self.hardware.injected)
            if self.options.sim:
                # All simulated robots share this machine's monotonic clock: with an unskewed time
                # master (omni-sim's leader), fleet time minus it is the synchronization error.
                row["clock_error_ms"] = (self.clock.time() - time.monotonic()) * 1e3
            self._log_file.write(row)

    def _shutdown(self) -> None:
        """Drives quick-stopped and disabled, then camera, network, buses closed; never raises.
        systemd is told the service stops, and each step that completes feeds its watchdog: a
        shutdown that goes on is no hung loop (a slow one, past WatchdogSec, was killed by the
        watchdog mid-way, so the stop also lengthens the watchdog to ``STOP_WATCHDOG_S``); one that
        hangs is TimeoutStopSec's."""
        self.notifier.notify(STOPPING="1", WATCHDOG="1", WATCHDOG_USEC=str(round(STOP_WATCHDOG_S * 1e6)))
        if self._supply_monitor is not None:
            self._supply_monitor.close()  # its SDO reads end before the drives are disabled
        try:
            self.bank.close()
        except Exception:
            log.exception("closing the drives")
        log.info("drives quick-stopped and disabled")
        self.notifier.notify(WATCHDOG="1")
        for close in self._closers:
            try:
                close()
            except Exception:
                log.exception("closing %s", close)
            self.notifier.notify(WATCHDOG="1")
        if self._log_file is not None:
            self._log_file.close()
        try:
            self.supervisor.finish()
        except Exception:
            log.exception("finishing the supervisor")
        self.notifier.notify(STATUS="stopped")
        self.notifier.close()
