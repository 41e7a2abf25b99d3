"""A drive's own object dictionary checked against what the driver's safety promises need."""

from __future__ import annotations

import uuid
from pathlib import Path

import can
import canopen
import pytest

from drivers.cia402_requirements import OPTIONAL, REQUIRED, missing_optional, requirement_problem
from drivers.epos import EposBank
from drivers.epos_settings import DEFAULT_DCF
from drivers.wheel_drives import DriveError

DATA = Path(__file__).resolve().parent.parent / "drivers" / "data"
ROS2_EDS = DATA / "ros2_canopen_cia402_slave.eds"


def test_the_epos4_dictionary_has_every_object_the_driver_needs():
    dictionary = canopen.import_od(str(DEFAULT_DCF), 1)
    assert requirement_problem(dictionary) is None
    assert missing_optional(dictionary) == []


def test_a_drive_without_an_abort_connection_option_is_refused_and_says_why():
    """ros2_canopen's CiA 402 test drive has no 0x6007: what it does when the host's heartbeat
    stops is unknown, so it is refused, naming the object and the promise."""
    problem = requirement_problem(canopen.import_od(str(ROS2_EDS), 3))
    assert problem == (
        "no 0x6007 abort connection option code: without it, a drive that loses the host's heartbeat "
        "quick-stops instead of keeping its last 0x60FF cannot be relied on"
    )
    missing = {requirement.address for requirement in missing_optional(canopen.import_od(str(ROS2_EDS), 3))}
    assert missing == {"0x607F", "0x603F"}


@pytest.mark.parametrize("requirement", REQUIRED + OPTIONAL, ids=lambda r: r.address)
def test_each_object_removed_from_the_epos4_dictionary_is_named(requirement):
    dictionary = canopen.import_od(str(DEFAULT_DCF), 1)
    entry = dictionary[requirement.index]
    if isinstance(entry, canopen.objectdictionary.ODVariable):
        del dictionary.indices[requirement.index]
        del dictionary.names[entry.name]
    else:
        sub = entry[requirement.subindex]
        del entry.subindices[requirement.subindex]
        del entry.names[sub.name]
    if requirement in REQUIRED:
        problem = requirement_problem(dictionary)
        assert problem is not None and problem.startswith(f"no {requirement.address} {requirement.name}:"), problem
    else:
        assert requirement_problem(dictionary) is None
        assert missing_optional(dictionary) == [requirement]


def test_an_object_of_the_wrong_access_is_named():
    dictionary = canopen.import_od(str(DEFAULT_DCF), 1)
    dictionary[0x6007].access_type = "ro"
    assert requirement_problem(dictionary).startswith("0x6007 abort connection option code is not writable (access ro)")
    dictionary = canopen.import_od(str(DEFAULT_DCF), 1)
    dictionary[0x60FF].pdo_mappable = False
    assert "0x60FF target velocity is not mappable into an RxPDO" in requirement_problem(dictionary)


def test_the_driver_refuses_such_a_drive_before_it_sends_anything():
    channel = uuid.uuid4().hex
    host, watcher = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    try:
        with pytest.raises(DriveError, match=r"ros2_canopen_cia402_slave\.eds: no 0x6007 abort connection option"):
            EposBank(host, dcf=ROS2_EDS)
        assert watcher.recv(timeout=0.2) is None  # not one frame: no NMT, no SDO, no heartbeat
    finally:
        host.shutdown()
        watcher.shutdown()
