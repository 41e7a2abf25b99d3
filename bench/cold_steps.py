"""The loop's small per-cycle steps, each timed right after a sleep of δ and back to back.

    python bench/cold_steps.py [--json] [--repeats 300]

The agent's loop sleeps between cycles, and in a slow phase of this machine the first run of
any code after a sleep costs many times what the same code costs back to back (the caches and
branch predictors of a core that idled, or that the host gave to another guest meanwhile): a
3 × 3 numpy product took 80 µs after a sleep of 20 ms and 4 µs back to back. Most of a cycle is
such steps, each run once. This bench times a few of them both ways, with the baseline of
:mod:`tools.machine_pace` in the same run, so that a change to one of them can be judged in
any phase: an empty call (the timer's own cost), numpy's array of three floats and its 3 × 3
product (what eq. 7 and its inverse are on three wheels), eq. 7 itself
(:meth:`drivers.kinematics.OmniKinematics.wheel_speeds`), the drives' feedback as the loop reads
it (:meth:`drivers.epos.EposBank.read` on a bus with no drives: its arithmetic, not its frames),
the odometry step (:meth:`drivers.odometry.WheelOdometry.update`, eq. 7 inverted and eq. 6) and
a follower's reference over its horizon from the leader's newest plan
(:meth:`robot_agent.formation.reference.ReferenceEstimator.reference`, N = 20, the paper's
formation on the lemniscate: two C loops), beside the same by numpy's arithmetic; and the camera
thread's per-frame steps, each once a frame after its own sleep in the agent: a frame's line
extraction (:meth:`localization.lines.LineExtractor.extract`) and the filter's
update and estimate on its points (:class:`localization.mcl.MonteCarloLocalization`, tracking a
standing robot: 300 particles).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
import uuid
from collections.abc import Callable, Iterator

import _paths  # noqa: F401 (first: puts the repository on sys.path, keeps bench/can.py from shadowing python-can)
import numpy as np

from comms.messages import SCHEMA_VERSION, LeaderPlan
from drivers.can_bus import open_bus
from drivers.kinematics import WheelGearing, paper_layout
from drivers.odometry import WheelOdometry
from drivers.sim.camera import SimulatedCamera
from drivers.wheel_drives import WheelDrives, open_wheel_drives
from localization.camera import CameraModel
from localization.field import Field
from localization.lines import LineExtractor
from localization.mcl import MonteCarloLocalization
from robot_agent.config.formation_file import paper_formation
from robot_agent.formation.reference import ReferenceEstimator, leader_motion
from robot_agent.geometry import Path, follower_reference
from tools.machine_pace import baseline, print_rows, timing

PERIOD_S = 0.02  # the agent's default sampling period δ


@contextlib.contextmanager
def idle_bank() -> Iterator[WheelDrives]:
    """An EPOS4 bank of three drives on a virtual bus of its own, not started (nothing answers)."""
    bus = open_bus(f"virtual:cold-steps-{uuid.uuid4().hex}")
    try:
        yield open_wheel_drives("epos4", bus, (1, 2, 3), gearing=WheelGearing.uniform(12.0, 2000, (1, -1, 1)))
    finally:
        bus.shutdown()


def steps(bank: WheelDrives) -> dict[str, Callable[[int], object]]:
    """The steps by name, each a function of the call's number (so no two calls are alike)."""
    kinematics = paper_layout(30.0, 0.185, 0.04)
    odometry = WheelOdometry(kinematics)
    matrix = np.eye(3)
    vector = np.ones(3)
    angles = [np.array([0.01 * k, 0.02 * k, -0.01 * k]) for k in range(1000)]  # made before the timing
    field, model = Field(), CameraModel()
    extractor = LineExtractor(model)
    pose = (0.5, 0.3, 0.2)  # m, m, rad: in view of the centre circle and the halfway line
    frame = SimulatedCamera(field, model, seed=1).render(pose, pixels=extractor.pixels_read())
    points = extractor.extract(frame)
    particles = MonteCarloLocalization(field, seed=0)
    particles.initialize(pose, (0.02, 0.02, 0.02))

    def update(k: int) -> None:
        particles.predict((0.0, 0.0, 0.0))
        particles.update(points)
        particles.estimate()

    for _ in range(20):  # until it tracks with its tracking count
        update(0)
    estimator = ReferenceEstimator(Path.lemniscate(), paper_formation(), follower_id=2)
    estimator.update(
        LeaderPlan(
            version=SCHEMA_VERSION, fleet="bench", sender=0, incarnation=1, seq=1, stamp=5.0, s=3.0,
            s_dot=[0.4] * 20, dt=PERIOD_S, pose=(0.0, 0.0, 0.0), formation_version=1,
        )
    )  # fmt: skip

    def numpy_reference(now: float) -> object:
        """What the estimator's two C loops compute, by numpy's arithmetic (the tests' reference)."""
        assert estimator.plan is not None
        motion = leader_motion(estimator.plan, now + PERIOD_S * np.arange(21))
        return follower_reference(estimator.path, estimator.formation, 2, motion.s, motion.s_dot)

    return {
        "an empty call": lambda k: None,
        "numpy: an array of three floats": lambda k: np.array([1.0 * k, 2.0, 3.0]),
        "numpy: a 3 × 3 product": lambda k: matrix @ vector,
        "eq. 7: wheel speeds of a body velocity": lambda k: kinematics.wheel_speeds(0.3, 0.1 * (k % 3), 0.2),
        "the drives' feedback (a bank's read)": lambda k: bank.read(),
        "the odometry step (eq. 7 inverted, eq. 6)": lambda k: odometry.update(angles[k % len(angles)]),
        "a follower's reference over its horizon (N = 20)": lambda k: estimator.reference(
            5.01 + 1e-4 * (k % 100), PERIOD_S, 20
        ),
        "the same in numpy (leader_motion, follower_reference)": lambda k: numpy_reference(5.01 + 1e-4 * (k % 100)),
        "a frame's line extraction": lambda k: extractor.extract(frame),
        f"a frame's update and estimate ({len(particles.particles)} particles)": update,
    }


def timed(step: Callable[[int], object], sleep_s: float, repeats: int) -> list[float]:
    """CPU seconds of the calling thread per call of ``step``, each after a sleep of ``sleep_s``."""
    times = []
    for k in range(repeats):
        if sleep_s:
            time.sleep(sleep_s)
        start = time.thread_time()
        step(k)
        times.append(time.thread_time() - start)
    return times


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--repeats", type=int, default=300)
    args = parser.parse_args(argv)
    results = baseline(PERIOD_S)
    with idle_bank() as bank:
        for name, step in steps(bank).items():
            results.append(timing(f"{name}, after a sleep of δ", timed(step, PERIOD_S, args.repeats)))
            results.append(timing(f"{name}, back to back", timed(step, 0.0, args.repeats)))
    print_rows(results, args.json, width=70)
    return 0


if __name__ == "__main__":
    sys.exit(main())
