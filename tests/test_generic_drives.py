"""Any CiA 402 drive beside the maxon EPOS4: the robot file's ``[drives] backend = "cia402"``,
the drive's own EDS and its velocity unit, through the configuration, the agent's simulated
hardware, ``omni-doctor`` and ``omni-calibrate wheels``. (The drive hazards themselves run on both
backends in tests/test_drive_safety.py, test_can_drivers.py and test_sim_epos.py.)"""

from __future__ import annotations

import re
import shutil
from pathlib import Path as FilePath

import pytest
from test_config import check_in_a_process
from test_wheel_layouts import robot_file

from robot_agent.config.robot import load_robot_config
from robot_agent.config.toml_reader import ConfigError

DATA = FilePath(__file__).resolve().parent.parent / "drivers" / "data"
GENERIC = 'backend = "cia402"\ndictionary = "drive.eds"\nvelocity_unit = "increments_per_s"\n'


def generic_robot(folder: FilePath, drives: str = GENERIC, eds: str = "cia402_drive.eds") -> FilePath:
    """The four-wheel X robot of test_wheel_layouts on generic CiA 402 drives (``drives``: the
    keys added to its ``[drives]``; ``eds``: the file of drivers/data/ copied as drive.eds)."""
    file = robot_file(folder)
    shutil.copyfile(DATA / eds, folder / "drive.eds")
    text, found = re.subn(r"(?m)^\[drives\][^\n]*\n", lambda m: m.group(0) + drives, file.read_text(), count=1)
    assert found == 1
    file.write_text(text)
    return file


def test_a_generic_drive_robot_loads_with_its_dictionary_and_unit(tmp_path):
    robot = load_robot_config(generic_robot(tmp_path))
    assert robot.drives.backend == "cia402" and robot.drives.velocity_unit == "increments_per_s"
    assert robot.drives.dictionary == tmp_path / "drive.eds"


@pytest.mark.parametrize(
    "drives, eds, key, message",
    [
        (
            'backend = "cia402"\nvelocity_unit = "rpm"\n',
            "cia402_drive.eds",
            "drives.dictionary",
            "needs the drives' own",
        ),
        ('backend = "cia402"\ndictionary = "drive.eds"\n', "cia402_drive.eds", "drives.velocity_unit", "needs the"),
        (
            'backend = "cia402"\ndictionary = "other.eds"\nvelocity_unit = "rpm"\n',
            "cia402_drive.eds",
            "drives.dictionary",
            "file not found",
        ),
        # ros2_canopen's drive as published: no 0x6007, so nothing says it stops without the host.
        (GENERIC, "ros2_canopen_cia402_slave.eds", "drives.dictionary", "no 0x6007 abort connection option code"),
        (GENERIC, "README.md", "drives.dictionary", "is no EDS or DCF canopen can read"),
        ('velocity_unit = "increments_per_s"\n', "cia402_drive.eds", "drives.velocity_unit", "the EPOS4 counts in rpm"),
    ],
)
def test_a_drive_that_cannot_be_driven_safely_is_one_line_and_exit_2(tmp_path, drives, eds, key, message):
    """Refused when the file loads, not when the robot starts: a drive without the objects the
    safety promises need, a dictionary missing or unreadable, a unit not stated."""
    file = generic_robot(tmp_path, drives, eds)
    with pytest.raises(ConfigError) as info:
        load_robot_config(file)
    assert info.value.key == key and message in str(info.value), str(info.value)
    result = check_in_a_process(file)
    assert result.returncode == 2, result.stdout + result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert key in line and message in line, line


def test_omni_doctor_checks_four_generic_drives(tmp_path, capsys):
    from tools import doctor

    file = generic_robot(tmp_path)
    code = doctor.main(["--config", str(file), "--sim", "--skip", "clock,zenoh,camera,certificates"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert [line.split(":")[0] for line in out.splitlines() if line.startswith("ok    drive ")] == [
        f"ok    drive {wheel}" for wheel in (1, 2, 3, 4)
    ], out
    assert "0x00000555" in out  # the generic drive's vendor id, from its EDS


def test_omni_calibrate_wheels_on_generic_drives(tmp_path, capsys):
    """Lifted and on the floor, as on the EPOS4; the drive's resolution from 0x608F, and a wrong
    encoder resolution found by the spin (the drive's own 0x608F follows the simulated encoder,
    so the check at start refuses it too: calibrate reports instead of refusing)."""
    from tools import calibrate

    file = generic_robot(tmp_path)
    assert calibrate.main(["wheels", "--config", str(file), "--sim", "--yes", "--ground", "1,0.5,0.3"]) == 0
    output = capsys.readouterr().out
    assert "position encoder resolution 2000 increments per turn (0x608F)" in output, output
    assert all(f"spinning wheel {wheel}" in output for wheel in (1, 2, 3, 4)), output
    assert "geometry: +x, +y and +ω move the robot as eq. 7 says" in output
    assert calibrate.main(["wheels", "--config", str(file), "--sim", "--yes", "--inject-counts", "2:4000"]) == 1
    output = capsys.readouterr().out
    assert "wheel 2: the drive's 0x608F position encoder resolution is 4000" in output, output
