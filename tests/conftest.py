"""Shared fixtures: the paper's path and formation (built once per test module), and CAN rigs."""

from __future__ import annotations

import pytest
from can_helpers import BUS_KINDS, DRIVE_MODELS, GEARING, RIG_TIMEOUTS, ForeignMaster, new_bank, new_drives, new_spec
from vm import guest

from drivers.can_bus import open_bus
from robot_agent.config.formation_file import paper_formation
from robot_agent.geometry import Formation, Path


@pytest.fixture(scope="module")
def lemniscate() -> Path:
    """Eq. 16 with a = 2.3 m."""
    return Path.lemniscate()


@pytest.fixture(scope="module")
def paper() -> Formation:
    """The paper's triangle → column → triangle formation."""
    return paper_formation()


@pytest.fixture(params=BUS_KINDS)
def bus_spec(request) -> str:
    """A CAN channel of its own for this test: python-can virtual, or SocketCAN vcan0."""
    return new_spec(request.param)


@pytest.fixture
def buses(bus_spec):
    """Two buses that see each other: one for the drives, one for the driver."""
    drive_bus, host_bus = open_bus(bus_spec), open_bus(bus_spec)
    yield drive_bus, host_bus
    drive_bus.shutdown()
    host_bus.shutdown()


@pytest.fixture(params=DRIVE_MODELS)
def drive_model(request) -> str:
    """A drive backend and its simulated drive: the maxon EPOS4, or a generic CiA 402 drive."""
    return request.param


def _rig(buses, model: str):
    drive_bus, host_bus = buses
    drives = new_drives(model, drive_bus).start()
    bank = new_bank(model, host_bus, gearing=GEARING, **RIG_TIMEOUTS)
    bank.start()
    return drives, bank


@pytest.fixture
def rig(buses, drive_model):
    """Simulated drives and a started driver, of each backend; everything closed afterwards."""
    drives, bank = _rig(buses, drive_model)
    yield drives, bank
    bank.close()
    drives.close()


@pytest.fixture
def epos_rig(buses):
    """The rig with EPOS4 drives only: for what only maxon's drives have (0x2200, warning EMCYs)."""
    drives, bank = _rig(buses, "epos4")
    yield drives, bank
    bank.close()
    drives.close()


@pytest.fixture
def master(bus_spec):
    """A foreign CANopen master on the same channel."""
    peer = ForeignMaster(bus_spec)
    yield peer
    peer.close()


# How the suite runs in parallel (pyproject: ``-n 2 --dist loadgroup``, pytest-xdist):


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The QEMU guests first, one after the other on one worker (they are the longest, 3 and
    2.5 minutes, and two at once were slower than one after the other), while the other worker
    runs the rest of the suite beside them. The tests on SocketCAN vcan0 also run one at a time:
    they share the one interface, its node ids and its SYNC."""
    for item in items:
        if item.get_closest_marker("vcan"):
            item.add_marker(pytest.mark.xdist_group("vcan0"))
    items.sort(key=lambda item: item.get_closest_marker("guest") is None)


def pytest_xdist_setupnodes(config: pytest.Config, specs: list) -> None:
    """Before the workers start, while the machine is quiet: this host's time for the guest's
    slowness workload, which the workers inherit. Beside one of the other worker's agent tests
    the host took 31-54 ms instead of 17-25 ms: a guest test that measured it then would get a
    factor a half to a third of the guest's, and bounds that much too short."""
    guest.remember_host_reference()
