"""The two roles of a robot, each one object behind one interface, so the agent's loop never asks
which it runs: a new role is a new class here.

* :class:`LeaderRole`: the fleet's time master; follows the path with the virtual vehicle ṡ in
  its cost (eq. 13), paced by its followers (:mod:`robot_agent.formation.followers`), and publishes its plan.
* :class:`FollowerRole`: synchronizes its fleet clock with the leader, rebuilds its reference from
  the leader's plans (eqs. 4-5, :mod:`robot_agent.formation.reference`) and tracks it (eq. 15).

A role is built from the configuration, then :meth:`connect` ed to the session (before the
drives start), then asked once per cycle for its supervisor inputs (:meth:`inputs`), its control
(:meth:`control`: a solution, or None when it has nothing to track) and its run-log fields.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Any, Protocol

from comms import topics
from comms.clock import ClockServer, ClockSynchronizer, FleetClock
from comms.messages import LeaderPlan, RobotState
from comms.publisher import PLAN_QOS, Identity, Publisher
from comms.receiver import Receiver
from robot_agent.config.robot import RobotConfig
from robot_agent.control import FollowerMPC, LeaderMPC
from robot_agent.control.follower import FollowerSolution
from robot_agent.control.leader import LeaderSolution
from robot_agent.control.mpc import Solution
from robot_agent.formation.followers import FollowerWatch, SpeedRamp
from robot_agent.formation.leader_progress import LeaderProgress
from robot_agent.formation.reference import PlanLimits, ReferenceEstimator
from robot_agent.geometry import LEADER, Formation
from robot_agent.sim.impaired_link import ImpairedLink

log = logging.getLogger("omni-agent")

# The leader's plans kept until the follower's loop takes them: 1.3 s of plans at 50 Hz.
PLANS_QUEUED = 64


@dataclass(frozen=True)
class RoleInputs:
    """What a role tells the supervisor each cycle."""

    clock_synchronized: bool
    leader_plan_fresh: bool
    leader_problem: str | None


class Role(Protocol):
    """One robot's part in the formation (see the module docstring)."""

    name: str  # "leader" or "follower"
    is_follower: bool
    # The current reference pose (x, y, θ) [m, m, rad] and velocity (u, ω) [m/s, rad/s], for
    # telemetry; NaN / zero until the first solve.
    reference: tuple[float, float, float]
    reference_velocity: tuple[float, float]

    def connect(self, session: Any, stop: threading.Event, closers: list[Callable[[], object]]) -> bool:
        """Join the fleet (False: it could not, and said why); closers collects what to close."""
        ...

    def deliver(self) -> None:
        """Once per cycle, before :meth:`inputs`: the plans heard since the last cycle are
        taken (and the simulated impaired link hands over its own)."""
        ...

    def inputs(self, now: float) -> RoleInputs: ...

    def control(self, pose: tuple[float, float, float], dt: float, now: float) -> Solution | None:
        """This cycle's solve at fleet time ``now``; it tells no one (see :meth:`publish`)."""
        ...

    def publish(self, solution: Solution, pose: tuple[float, float, float], dt: float, now: float) -> None:
        """What the fleet hears of a solution the robot drives (the leader's plan), once it is applied."""
        ...

    def idle(self, now: float) -> None:
        """A cycle in which the robot may not move (its wheels are told zero), at fleet time ``now``."""
        ...

    def homed(self, pose: tuple[float, float, float]) -> None:
        """The robot arrived at its start pose by an operator's home (the leader's next run
        starts from the path's start)."""
        ...

    def operator_resumed(self) -> None:
        """An operator's resume reached this robot (robot_agent.safety.commands took it)."""
        ...

    def heard(self, state: RobotState, now: float) -> None:
        """Another robot's state, heard by fleet time ``now`` [s] (the loop's thread takes every
        robot's each cycle)."""
        ...

    def log_fields(self, row: dict[str, Any], solution: Solution | None) -> None: ...


@dataclass(frozen=True)
class RoleContext:
    """What a role is built from besides the configuration, the identity, the clock and the start.

    Attributes:
        state_dir: where the leader keeps its progress across restarts (None: not kept).
        plan_loss, plan_latency: a follower's impaired plan link in simulation ([0, 1), [s]).
        plans_cut: set while the simulated world keeps the plans from a follower.
    """

    state_dir: FilePath | None
    plan_loss: float
    plan_latency: float
    plans_cut: threading.Event | None


class LeaderRole:
    """The leader (robot 0): see the module docstring."""

    name = "leader"
    is_follower = False

    @staticmethod
    def slot_problem(robot_id: int, formation: Formation) -> str | None:
        """Why robot ``robot_id`` cannot take this role in ``formation`` (None: it can)."""
        return None if robot_id == LEADER else "the leader is robot 0 (the formation's reference point)"

    @classmethod
    def build(cls, config: RobotConfig, identity: Identity, clock: FleetClock, start, context: RoleContext):
        progress = LeaderProgress(context.state_dir) if context.state_dir is not None else None
        return cls(config, identity, clock, start, progress)

    def __init__(
        self, config: RobotConfig, identity: Identity, clock: FleetClock, start, progress: LeaderProgress | None = None
    ) -> None:
        """``progress``: where the last run's virtual vehicle was (robot_agent.formation.leader_progress);
        the virtual vehicle starts at the projection of ``start`` near it, else near s = 0."""
        self.config, self.identity, self.clock = config, identity, clock
        self.fleet = config.fleet
        self.progress = progress
        # s moves through a stall as far as the followers extrapolate its plans.
        self.controller = LeaderMPC(self.fleet.path, config.control, max_gap_s=self.fleet.network.plan_timeout)
        last = progress.read() if progress is not None else None
        s = self.controller.reset(start, s_guess=0.0 if last is None else last.s)
        if last is not None:
            log.info("the last run's virtual vehicle was at s = %.2f m: going on from s = %.2f m", last.s, s)
        self.followers = FollowerWatch(self.fleet.formation.followers, config.supervisor)
        if last is not None and last.followers:
            self.followers.expect(last.followers)
            log.info("followers %s ran in the last run: waiting for each", list(last.followers))
        self.speed = SpeedRamp(config.control.desired_speed, config.supervisor.brake_m_s2)
        self.pace_reason: str | None = None
        self.reference: tuple[float, float, float] = (math.nan,) * 3
        self.reference_velocity: tuple[float, float] = (0.0, 0.0)
        self._plans: Publisher[LeaderPlan] | None = None

    def connect(self, session: Any, stop: threading.Event, closers: list[Callable[[], object]]) -> bool:
        fleet = self.fleet.name
        server = ClockServer(session, self.identity, self.clock)
        closers.insert(0, server.close)
        self._plans = Publisher(
            session, topics.leader_plan(fleet), LeaderPlan, self.identity, self.clock.time, PLAN_QOS
        )
        return True

    def heard(self, state: RobotState, now: float) -> None:
        """A follower's state: the leader's pace waits for it (robot_agent.formation.followers)."""
        self.followers.offer(state, now)

    def deliver(self) -> None:
        pass

    def inputs(self, now: float) -> RoleInputs:
        return RoleInputs(clock_synchronized=True, leader_plan_fresh=True, leader_problem=None)

    def control(self, pose: tuple[float, float, float], dt: float, now: float) -> LeaderSolution:
        """Eq. 13 at the followers' pace."""
        pace = self.followers.pace(now)
        if pace.reason != self.pace_reason:
            log.info("%s", pace.reason or "followers all running: on at full speed")
            self.pace_reason = pace.reason
        desired = self.speed.toward(self.config.control.desired_speed * pace.scale, dt)
        solution = self.controller.solve(pose, dt, desired_speed=desired, now=now)
        # The virtual vehicle: the point p(s) with the path's heading, which eq. 2's errors are taken in.
        x, y, theta, kappa = solution.frame
        self.reference = (x, y, theta)
        self.reference_velocity = (float(solution.s_dot[0]), kappa * float(solution.s_dot[0]))
        if self.progress is not None and self.progress.due():  # the watch is asked only then
            self.progress.record(solution.s, followers=self.followers.ran())
        return solution

    def publish(self, solution: Solution, pose: tuple[float, float, float], dt: float, now: float) -> None:
        """The plan the followers rebuild their references from, stamped with this cycle's
        fleet time ``now`` (at which its s holds); only of a solution the leader drives."""
        assert self._plans is not None, "connect() first"
        assert isinstance(solution, LeaderSolution)
        self._plans.put(
            stamp=now,
            s=solution.s,
            s_dot=solution.s_dot.tolist(),  # Python floats, one call (not one a step)
            dt=dt,
            pose=tuple(float(v) for v in pose),
            formation_version=self.fleet.formation.version,
        )

    def idle(self, now: float) -> None:
        """Holding or stopped: the virtual vehicle stops where it is (a long gap between solves
        is then a hold, not a stall of the loop during which the wheels kept turning)."""
        self.controller.pause(now)

    def operator_resumed(self) -> None:
        pass

    def homed(self, pose: tuple[float, float, float]) -> None:
        """Back at the start pose: the next run starts from the path's start (s near 0), as the
        next start of the leader's process would, and its progress file says so."""
        s = self.controller.reset(pose, s_guess=0.0)
        log.info("home: the virtual vehicle starts again from s = %.2f m", s)
        if self.progress is not None:
            self.progress.record(s, followers=self.followers.ran(), force=True)

    def log_fields(self, row: dict[str, Any], solution: Solution | None) -> None:
        row["desired_speed"] = self.speed.speed
        if self.pace_reason is not None:
            row["pace"] = self.pace_reason
        if isinstance(solution, LeaderSolution):
            row["reference"] = list(self.reference)
            row["s"] = solution.s
            row["plans"] = self._plans.seq if self._plans is not None else 0


class FollowerRole:
    """A follower (robot 1..): see the module docstring.

    ``plan_loss`` and ``plan_latency`` [s] impair the plans' link in simulation (--sim only);
    while ``plans_cut`` is set no plan reaches the follower (the simulated hardware's fault)."""

    name = "follower"
    is_follower = True

    @staticmethod
    def slot_problem(robot_id: int, formation: Formation) -> str | None:
        """Why robot ``robot_id`` cannot take this role in ``formation`` (None: it can)."""
        if robot_id in formation.followers:
            return None
        return f"the formation has followers {formation.followers}"

    @classmethod
    def build(cls, config: RobotConfig, identity: Identity, clock: FleetClock, start, context: RoleContext):
        return cls(config, identity, clock, context.plan_loss, context.plan_latency, context.plans_cut)

    def __init__(
        self,
        config: RobotConfig,
        identity: Identity,
        clock: FleetClock,
        plan_loss: float = 0.0,
        plan_latency: float = 0.0,
        plans_cut: threading.Event | None = None,
    ) -> None:
        self.config, self.identity, self.clock = config, identity, clock
        self.plans_cut = plans_cut
        self.fleet = config.fleet
        network = self.fleet.network
        self.controller = FollowerMPC(config.control)
        limits = PlanLimits.of(network, self.fleet.formation.version)
        self.estimator = ReferenceEstimator(
            self.fleet.path, self.fleet.formation, identity.sender, network.plan_timeout, limits
        )
        self.plan_loss, self.plan_latency = plan_loss, plan_latency
        self.link: ImpairedLink | None = None
        self.reference: tuple[float, float, float] = (math.nan,) * 3
        self.reference_velocity: tuple[float, float] = (0.0, 0.0)
        self._plans: Receiver[LeaderPlan] | None = None

    def connect(self, session: Any, stop: threading.Event, closers: list[Callable[[], object]]) -> bool:
        """Listen to the leader's plans, and synchronize the fleet clock with the leader in the
        background: a follower that is up before its leader (any boot order) runs its loop held,
        "synchronizing", until the leader answers; it never gives up on a leader that is late."""
        sync = ClockSynchronizer(
            session, self.identity, self.clock, master=LEADER, limits=self.fleet.network.clock_limits
        )
        sync.start(first=0.0)
        closers.insert(0, sync.close)

        def judge(plan: LeaderPlan) -> str | None:  # judged on this robot's fleet clock when the loop takes it
            if self.plans_cut is not None and self.plans_cut.is_set():
                return None  # the simulated world cut the link: as if it never came
            return self.estimator.offer(plan, self.clock.time())

        consumer: Callable[[LeaderPlan], object] = judge
        if self.plan_loss or self.plan_latency:
            self.link = ImpairedLink(judge, self.plan_loss, self.plan_latency, seed=self.identity.sender)
            consumer = self.link.offer
        fleet = self.fleet.name
        self._plans = Receiver(
            session, topics.leader_plan(fleet), LeaderPlan, fleet, on_message=consumer, senders={LEADER},
            queued=PLANS_QUEUED,
        )  # fmt: skip
        return True

    def deliver(self) -> None:
        """The plans that came since the last cycle, judged now (the impaired link's, in
        simulation, then hands over those whose latency has passed)."""
        if self._plans is not None:  # connected
            self._plans.take()
        if self.link is not None:
            self.link.deliver()

    def inputs(self, now: float) -> RoleInputs:
        return RoleInputs(
            clock_synchronized=self.clock.synchronized,
            leader_plan_fresh=not self.estimator.leader_lost(now),
            leader_problem=self.estimator.problem,
        )

    def control(self, pose: tuple[float, float, float], dt: float, now: float) -> FollowerSolution | None:
        """Eq. 15 on the reference from the newest plan; None when the plans give none (it holds)."""
        reference = self.estimator.reference(now, dt, self.controller.settings.horizon)
        if reference is None:
            return None
        self.reference = reference.pose(0)
        self.reference_velocity = reference.velocity(0)
        return self.controller.solve(pose, reference, dt)

    def publish(self, solution: Solution, pose: tuple[float, float, float], dt: float, now: float) -> None:
        """A follower's solutions are its own: the fleet hears its state, not its plan."""

    def idle(self, now: float) -> None:
        """Nothing to do: the reference comes from the leader's plans."""

    def homed(self, pose: tuple[float, float, float]) -> None:
        """Nothing: its reference comes from the leader's plans, wherever the leader is."""

    def operator_resumed(self) -> None:
        """The operator vouches for the leader: its next incarnation is followed wherever it starts."""
        self.estimator.confirm_restart()

    def heard(self, state: RobotState, now: float) -> None:
        """Nothing: a follower follows the leader's plans, not the others' states."""

    def log_fields(self, row: dict[str, Any], solution: Solution | None) -> None:
        row["plans"] = self.estimator.plans
        age = self.estimator.age(row["t"])
        if math.isfinite(age):
            row["plan_age"] = age
        if solution is not None:
            row["reference"] = list(self.reference)


# The roles by the name the command line, the state message and the tools give them.
ROLES: dict[str, type[LeaderRole] | type[FollowerRole]] = {role.name: role for role in (LeaderRole, FollowerRole)}
