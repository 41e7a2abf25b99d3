"""Wheel layouts as data: the robot file's ``[[kinematics.wheels]]`` (any number of omni wheels
anywhere on the body) through the configuration, the drives and the controller."""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path as FilePath

import numpy as np
import pytest
from can_helpers import RIG_TIMEOUTS, new_bank, new_drives, reaches
from test_config import check_in_a_process

from drivers.kinematics import WheelGearing
from drivers.sim import motors_of
from robot_agent.config.robot import load_robot_config
from robot_agent.config.toml_reader import ConfigError
from tools import sim

EXAMPLES = FilePath(__file__).resolve().parent.parent / "examples"

PAPER_KINEMATICS = re.compile(r"wheel_angle_deg = 30\.0.*?\nwheel_distance_m = 0\.185[^\n]*\n", re.S)
SIGNS = "wheel_signs = [1, 1, 1]         # -1 for a motor mounted the other way round\n"

# The common four-wheel X layout: a wheel at each corner of a square, axles towards the centre;
# the third wheel with another gear and encoder, mounted the other way round.
FOUR_X = """\
[[kinematics.wheels]]
angle_deg = 45.0
distance_m = 0.2
[[kinematics.wheels]]
angle_deg = 135.0
distance_m = 0.2
[[kinematics.wheels]]
x_m = -0.14142135623730953
y_m = -0.14142135623730953
rolling_deg = -45.0
gear_ratio = 19.0
encoder_counts_per_turn = 4096
sign = -1
[[kinematics.wheels]]
angle_deg = -45.0
distance_m = 0.2
radius_m = 0.05
"""


def robot_file(folder: FilePath, wheels: str = FOUR_X, node_ids: str = "[1, 2, 3, 4]") -> FilePath:
    """examples/robot.toml with ``wheels`` for the paper's three (appended, since an array of
    tables ends its table) and ``node_ids``."""
    shutil.copy(EXAMPLES / "fleet.toml", folder / "fleet.toml")
    text = (EXAMPLES / "robot.toml").read_text()
    text, found = PAPER_KINEMATICS.subn("", text)
    assert found == 1 and SIGNS in text
    text = text.replace(SIGNS, "").replace("node_ids = [1, 2, 3]", f"node_ids = {node_ids}")
    (folder / "robot.toml").write_text(text + "\n" + wheels)
    return folder / "robot.toml"


def test_a_four_wheel_x_robot_loads_with_one_drive_and_gear_per_wheel(tmp_path):
    robot = load_robot_config(robot_file(tmp_path))
    kinematics, gearing = robot.drive.kinematics, robot.drive.gearing
    assert kinematics.count == 4 and robot.drive.per_wheel
    assert [(m.position_deg, m.rolling_deg) for m in kinematics.wheel_mounts()] == [
        (45.0, 135.0),
        (135.0, -135.0),
        (-135.0, -45.0),
        (-45.0, 45.0),
    ]
    assert [wheel.radius for wheel in kinematics.wheels] == [0.04, 0.04, 0.04, 0.05]
    assert gearing.gear_ratios == (12.0, 12.0, 19.0, 12.0) and gearing.encoder_counts == (2000, 2000, 4096, 2000)
    assert gearing.signs == (1, 1, -1, 1)
    assert robot.drives.node_ids == (1, 2, 3, 4)
    # The NMPC's wheel limits are the robot's four wheels.
    assert len(robot.control.wheel_matrix) == 4
    np.testing.assert_allclose(robot.control.wheel_matrix, kinematics.wheel_matrix)
    # x and y place a wheel as angle and distance do.
    np.testing.assert_allclose(kinematics.wheels[2].position, (-0.2 / math.sqrt(2), -0.2 / math.sqrt(2)))
    assert kinematics.wheels[2].distance == pytest.approx(0.2)


def test_without_node_ids_a_robot_has_one_drive_per_wheel_numbered_from_one(tmp_path):
    file = robot_file(tmp_path)
    file.write_text(file.read_text().replace("node_ids = [1, 2, 3, 4]\n", ""))
    assert load_robot_config(file).drives.node_ids == (1, 2, 3, 4)


def test_the_paper_layout_in_the_example_is_eq_7():
    robot = load_robot_config(EXAMPLES / "robot.toml")
    delta = math.radians(30.0)
    c, s = math.cos(delta), math.sin(delta)
    paper = np.array([[c, s, 0.185], [-c, s, 0.185], [0.0, -1.0, 0.185]])
    assert np.array_equal(robot.drive.kinematics.rim_matrix, paper)
    assert not robot.drive.per_wheel


# A layout whose wheels all roll forward: it cannot move sideways.
TANK = "".join(
    f"[[kinematics.wheels]]\nx_m = {x}\ny_m = {y}\nrolling_deg = 0.0\n"
    for x, y in ((0.2, 0.2), (-0.2, 0.2), (-0.2, -0.2), (0.2, -0.2))
)


@pytest.mark.parametrize(
    "wheels, node_ids, key, message",
    [
        (TANK, "[1, 2, 3, 4]", "kinematics.wheels", "the wheels cannot produce every body motion"),
        (FOUR_X, "[1, 2, 3]", "drives.node_ids", "4 different CANopen node ids, one per wheel"),
        (FOUR_X, "[1, 2, 3, 3]", "drives.node_ids", "4 different CANopen node ids"),
        (
            FOUR_X.replace("angle_deg = 45.0\n", "angle_deg = 45.0\nx_m = 0.1\n", 1),
            "[1, 2, 3, 4]",
            "kinematics.wheels[0]",
            "place the wheel with angle_deg and distance_m, or with x_m and y_m (given: angle_deg, distance_m, x_m)",
        ),
        (
            FOUR_X.replace("distance_m = 0.2\n", "", 1),
            "[1, 2, 3, 4]",
            "kinematics.wheels[0]",
            "(given: angle_deg)",
        ),
        (FOUR_X + "wheel_distance_m = 0.2\n", "[1, 2, 3, 4]", "kinematics.wheels[3].wheel_distance_m", "unknown key"),
        (FOUR_X.replace("sign = -1", "sign = 2"), "[1, 2, 3, 4]", "kinematics.wheels[2].sign", ""),
        ("[[kinematics.wheels]]\nangle_deg = 0.0\ndistance_m = 0.2\n" * 2, "[1, 2]", "kinematics.wheels", "length"),
    ],
)
def test_a_bad_layout_is_one_line_naming_its_key_and_exit_2(tmp_path, wheels, node_ids, key, message):
    file = robot_file(tmp_path, wheels, node_ids)
    with pytest.raises(ConfigError) as info:
        load_robot_config(file)
    assert info.value.key == key, str(info.value)
    assert message in str(info.value), str(info.value)
    result = check_in_a_process(file)
    assert result.returncode == 2, result.stdout + result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert key in line and message in line, line


def test_the_paper_keys_beside_a_layout_are_refused(tmp_path):
    file = robot_file(tmp_path)
    text = file.read_text().replace("[kinematics]", "[kinematics]\nwheel_distance_m = 0.185", 1)
    file.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_robot_config(file)
    assert info.value.key == "kinematics.wheel_distance_m"
    assert "describes the paper's three wheels" in str(info.value)


def test_the_paper_layout_needs_its_wheel_distance(tmp_path):
    shutil.copy(EXAMPLES / "fleet.toml", tmp_path / "fleet.toml")
    text = (EXAMPLES / "robot.toml").read_text()
    (tmp_path / "robot.toml").write_text(re.sub(r"\nwheel_distance_m = [^\n]*", "", text))
    with pytest.raises(ConfigError) as info:
        load_robot_config(tmp_path / "robot.toml")
    assert info.value.key == "kinematics.wheel_distance_m" and "[[kinematics.wheels]]" in str(info.value)


def test_four_drives_with_their_own_gears_come_up_turn_and_stop(buses, drive_model):
    """One drive per wheel (EPOS4s, or generic ones counting increments per second), as many as
    the layout has, each converted with its own gear and encoder: the bring-up's zero setpoints,
    the wheels at speed, and a quick stop of all four."""
    drive_bus, host_bus = buses
    gearing = WheelGearing((12.0, 12.0, 19.0, 12.0), (2000, 2000, 4096, 2000), (1, 1, -1, 1))
    drives = new_drives(drive_model, drive_bus, node_ids=(1, 2, 3, 4), motor=motors_of(gearing)).start()
    bank = new_bank(drive_model, host_bus, node_ids=(1, 2, 3, 4), gearing=gearing, **RIG_TIMEOUTS)
    try:
        bank.start()
        assert bank.read().enabled and len(bank.read().angles) == 4
        speeds = [2.0, -3.0, 4.0, 1.0]
        assert reaches(bank, speeds, timeout=2.0), bank.read().speeds
        # Wheel 3's motor turns the other way, 19:1 at 4096 increments: its drive sees that.
        rpm = drives.nodes[3].velocity_rpm
        assert rpm == pytest.approx(-4.0 * 19.0 * 60.0 / (2.0 * math.pi), rel=0.05)
        with pytest.raises(ValueError, match="expected 4 wheel speeds, got 3"):
            bank.set_wheel_speeds([0.0, 0.0, 0.0])
    finally:
        bank.close()
        drives.close()
    with pytest.raises(ValueError, match="one drive per wheel: 4 wheels"):
        new_bank(drive_model, host_bus, node_ids=(1, 2, 3), gearing=gearing)


MIXED = """
name = "mixed"
duration_s = 15.0
clock_offset_s = 0.3
clock_drift = 1e-4

[fleet]
name = "lab"
speed_m_s = 0.4
[fleet.path]
builtin = "lemniscate"
[fleet.formation]
builtin = "paper"

[robots]
count = 3
build = "four-x"
[[robots.build_of]]
id = 0
build = "paper"
"""


def test_a_three_wheel_leader_leads_four_wheel_followers(tmp_path):
    """The paper's experiment with a mixed fleet: the leader on the paper's three wheels and maxon
    EPOS4s, its followers on four (X layout) and generic CiA 402 drives, each with one drive per
    wheel; the formation holds as well."""
    (tmp_path / "mixed.toml").write_text(MIXED)
    out = tmp_path / "run"
    assert sim.main(["--scenario", str(tmp_path / "mixed.toml"), "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert [robot["exit_code"] for robot in summary["robots"]] == [0, 0, 0]
    assert summary["formation_error_rms_m"] <= 0.01 and summary["min_robot_distance_m"] >= 0.5
    assert abs(summary["leader_speed_mean_mps"] - 0.4) <= 0.02
    config = out / "config"
    leader = load_robot_config(config / "robot0.toml")
    assert leader.drive.kinematics.count == 3 and leader.drives.backend == "epos4"
    for follower in (1, 2):
        robot = load_robot_config(config / f"robot{follower}.toml")
        assert robot.drive.kinematics.count == 4 and robot.drives.node_ids == (1, 2, 3, 4)
        assert robot.drives.backend == "cia402" and robot.drives.velocity_unit == "increments_per_s"
        log = [json.loads(line) for line in (out / "logs" / f"robot{follower}.jsonl").read_text().splitlines()]
        moving = [row for row in log if row["state"] == "running"]
        assert moving and all(len(row["wheel_setpoints"]) == 4 for row in moving)
        # Four wheels that agree: what no rigid motion explains stays at the encoders' level.
        assert max(row["wheel_slip_mm"] for row in moving) < 1.0
    assert "wheel_slip_mm" not in json.loads((out / "logs/robot0.jsonl").read_text().splitlines()[-1])


def test_omni_doctor_checks_four_simulated_drives(tmp_path, capsys):
    from tools import doctor

    file = robot_file(tmp_path)
    code = doctor.main(["--config", str(file), "--sim", "--skip", "clock,zenoh,camera,certificates"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "4 wheels on nodes 1, 2, 3, 4" in out
    assert [line.split(":")[0] for line in out.splitlines() if line.startswith("ok    drive ")] == [
        f"ok    drive {wheel}" for wheel in (1, 2, 3, 4)
    ], out


def test_omni_calibrate_spins_each_of_four_wheels_and_names_the_wrong_one(tmp_path, capsys):
    """Lifted, each wheel alone; a motor wired backwards on wheel 4 and wheel 3's own encoder
    (4096 increments, 19:1) measured as the file says; the correction is that wheel's own line."""
    from tools import calibrate

    file = robot_file(tmp_path)
    assert calibrate.main(["wheels", "--config", str(file), "--sim", "--yes"]) == 0
    output = capsys.readouterr().out
    assert all(f"spinning wheel {wheel}" in output for wheel in (1, 2, 3, 4)), output
    assert "match the configuration" in output
    # On the floor: +x, +y and +ω through the four wheels' eq. 7, against what the camera saw.
    assert calibrate.main(["wheels", "--config", str(file), "--sim", "--yes", "--ground", "1,0.5,0.3"]) == 0
    assert "geometry: +x, +y and +ω move the robot as eq. 7 says" in capsys.readouterr().out
    assert calibrate.main(["wheels", "--config", str(file), "--sim", "--yes", "--inject-wrong-sign", "4"]) == 1
    output = capsys.readouterr().out
    assert "wheel 4: the encoder counts backwards" in output
    assert "[[kinematics.wheels]] number 4: sign = -1" in output and "wheel_signs" not in output
