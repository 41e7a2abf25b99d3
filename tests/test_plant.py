"""The simulated robot plant follows the drives' real motion."""

from __future__ import annotations

import dataclasses
import math
import time
import uuid
from pathlib import Path as FilePath

import numpy as np
import pytest

from drivers.can_bus import open_bus
from drivers.epos import EposBank
from drivers.kinematics import WheelGearing, paper_layout
from drivers.sim import SimulatedDrives
from drivers.sim.plant import SimulatedRobot, TurnedDriveFrame
from robot_agent.config.robot import load_robot_config
from robot_agent.hardware import HilHardware, SimulatedHardware

EXAMPLES = FilePath(__file__).resolve().parent.parent / "examples"


def test_the_true_pose_follows_the_commanded_body_velocity():
    channel = f"virtual:{uuid.uuid4().hex}"
    drive_bus, host_bus = open_bus(channel), open_bus(channel)
    drives = SimulatedDrives(drive_bus).start()
    gearing = WheelGearing.uniform(12.0, 2000)
    kinematics = paper_layout(30.0, 0.185, 0.04)
    robot = SimulatedRobot(drives, kinematics, gearing, pose=(1.0, 2.0, 0.0))
    bank = EposBank(host_bus, gearing=gearing)
    try:
        bank.start()
        start = time.monotonic()
        while time.monotonic() - start < 1.0:
            bank.set_wheel_speeds(kinematics.wheel_speeds(0.3, 0.0, 0.0))  # 0.3 m/s straight ahead
            robot.step()
            time.sleep(0.01)
        for _ in range(30):
            bank.set_wheel_speeds(np.zeros(3))
            robot.step()
            time.sleep(0.01)
        x, y, theta = robot.step()
        assert x - 1.0 == pytest.approx(0.3, rel=0.1)  # about 1 s at 0.3 m/s
        assert abs(y - 2.0) < 0.01 and abs(theta) < 0.01
    finally:
        bank.close()
        drives.close()
        drive_bus.shutdown()
        host_bus.shutdown()


def test_the_drives_true_positions_are_those_of_the_instant_they_are_read():
    """In a 10-minute omni-sim run the whole machine stalled for 100 ms. The first thread to run
    again was an agent's loop: it read the body before the motors' clock thread had stepped, so
    the body stood still for 100 ms and then jumped. The run log showed a 3.9 cm formation error,
    and the frame rendered at the stale pose a 3.6 cm localization error. Here the clock thread
    steps every 250 ms, as it does across such a stall: a read between two of its steps must see
    the motion up to the read."""
    channel = f"virtual:{uuid.uuid4().hex}"
    drive_bus, host_bus = open_bus(channel), open_bus(channel)
    drives = SimulatedDrives(drive_bus, clock_period=0.25).start()
    gearing = WheelGearing.uniform(12.0, 2000)
    kinematics = paper_layout(30.0, 0.185, 0.04)
    bank = EposBank(host_bus, gearing=gearing)
    try:
        bank.start()
        wheels = kinematics.wheel_speeds(0.25, 0.15, 0.0)  # every wheel turns
        started = time.monotonic()
        while time.monotonic() - started < 1.5:  # up to speed
            bank.set_wheel_speeds(wheels)
            time.sleep(0.02)
        bank.set_wheel_speeds(wheels)
        before, at = drives.motor_positions(), time.monotonic()
        time.sleep(0.05)
        after, later = drives.motor_positions(), time.monotonic()
        counts_per_s = drives.motor_velocities() / 60.0 * 2000
        assert np.all(np.abs(counts_per_s) > 1000)  # the motors turn
        np.testing.assert_allclose(np.subtract(after, before) / (later - at), counts_per_s, rtol=0.05)
    finally:
        bank.close()
        drives.close()
        drive_bus.shutdown()
        host_bus.shutdown()


def test_a_turned_drive_frame_is_a_robot_with_its_wheels_mounted_turned():
    """TurnedDriveFrame against a rim matrix built from wheels physically turned by ψ: each
    rolling direction turned by ψ, the ω term unchanged (eq. 7's rows, see drivers.kinematics)."""
    kinematics = paper_layout(30.0, 0.185, 0.04)
    for psi in (math.pi / 2, -0.3, math.pi):
        c, s = math.cos(psi), math.sin(psi)
        turned = kinematics.rim_matrix.copy()
        turned[:, :2] = kinematics.rim_matrix[:, :2] @ np.array([[c, s], [-s, c]])  # rows n_i → R(ψ) n_i
        frame = TurnedDriveFrame(kinematics, psi)
        for body in np.random.default_rng(3).uniform(-1, 1, (10, 3)):
            wheels = kinematics.wheel_speeds(*body)  # what the robot file's eq. 7 commands
            truth = np.linalg.solve(turned / 0.04, wheels)
            np.testing.assert_allclose(frame.body_velocity(wheels), truth, atol=1e-12)
    # Built 90° off, told to go forward, it goes left.
    forward = TurnedDriveFrame(kinematics, math.pi / 2).body_velocity(kinematics.wheel_speeds(0.2, 0.0, 0.0))
    np.testing.assert_allclose(forward, [0.0, 0.2, 0.0], atol=1e-12)


def test_the_logged_true_pose_is_the_pose_when_it_is_read_not_at_the_cycle_start():
    """A 10-minute omni-sim run showed a 5.7 cm formation "error" for one row: a stall of the
    whole machine between a cycle's start (where the body was stepped) and the row's timestamp.
    The body kept moving meanwhile; the row paired the old pose with the late time."""
    config = load_robot_config(EXAMPLES / "robot.toml")
    hardware = SimulatedHardware(config, 1, (0.0, 0.0, 0.0))
    try:
        hardware.bank.start()
        wheels = config.drive.kinematics.wheel_speeds(0.3, 0.0, 0.0)
        started = time.monotonic()
        while time.monotonic() - started < 0.8:  # up to speed
            hardware.tick(time.monotonic(), True)
            hardware.bank.set_wheel_speeds(wheels)
            hardware.true_pose()
            time.sleep(0.01)
        hardware.tick(time.monotonic(), True)
        hardware.bank.set_wheel_speeds(wheels)
        before = hardware.true_pose()
        time.sleep(0.1)  # the stall: nothing of the loop runs, the wheels keep turning
        after = hardware.true_pose()
        assert after[0] - before[0] >= 0.3 * 0.1 * 0.5  # it moved during the stall, and it shows
        # Stepping the body is the simulation's work, though the loop's thread does it: counted
        # apart (robot_agent.runtime.cpu_usage), and no more than this thread's CPU so far.
        assert 0.0 < hardware.simulation_on_agent() <= time.thread_time()
    finally:
        hardware.bank.close()
        for close in hardware.closers:
            close()


def test_hardware_in_the_loop_counts_its_simulated_body_as_the_simulations():
    """In the loop as in the simulation, stepping the simulated body on the loop's thread (the run
    log's true pose) is the simulation's CPU, not the agent's: HIL's figure counted it as the agent's."""
    channel = f"virtual:hil-{uuid.uuid4().hex}"
    base = load_robot_config(EXAMPLES / "robot.toml")
    config = dataclasses.replace(base, drives=dataclasses.replace(base.drives, can=channel))
    drive_bus = open_bus(channel)
    drives = SimulatedDrives(drive_bus, config.drives.node_ids).start()
    hardware = HilHardware(config, 1, (0.0, 0.0, 0.0))
    try:
        hardware.bank.start()
        wheels = config.drive.kinematics.wheel_speeds(0.3, 0.0, 0.0)
        for _ in range(20):
            hardware.tick(time.monotonic(), True)
            hardware.bank.set_wheel_speeds(wheels)
            hardware.true_pose()
            time.sleep(0.01)
        assert 0.0 < hardware.simulation_on_agent() <= time.thread_time()
    finally:
        hardware.bank.close()
        for close in hardware.closers:
            close()
        drives.close()
        drive_bus.shutdown()
