"""The simulated robot plant follows the drives' real motion."""

from __future__ import annotations

import math
import time
import uuid

import numpy as np
import pytest

from drivers.can_bus import open_bus
from drivers.epos import EposBank
from drivers.kinematics import OmniKinematics, WheelGearing
from drivers.sim import SimulatedDrives
from drivers.sim.plant import SimulatedRobot


def test_the_true_pose_follows_the_commanded_body_velocity():
    channel = f"virtual:{uuid.uuid4().hex}"
    drive_bus, host_bus = open_bus(channel), open_bus(channel)
    drives = SimulatedDrives(drive_bus).start()
    gearing = WheelGearing(12.0, 2000)
    kinematics = OmniKinematics(math.pi / 6, 0.185, 0.04)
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
