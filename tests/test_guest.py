"""The tests that need a kernel this machine lacks, run in a QEMU guest (``tests/vm/``).

Every ``vcan`` test (SocketCAN on a real vcan0: the CAN rigs of ``test_can_drivers.py``,
``test_drive_safety.py``, ``test_sim_epos.py``, and the cross-process HIL of ``test_hil_vcan.py``)
runs with pytest inside the guest; none may skip there.

The agent's unit under Debian's systemd in the same guest is a probe run by hand for now
(``python tests/vm/systemd_guest.py``): under emulation one run takes about 13 minutes (each start
of the agent about 3), more than CI's budget (issue 20).

They need ``qemu-system-x86``, ``linux-image-amd64`` and ``busybox-static`` (Debian;
``tests/vm/install-packages.sh``, which ``.ci/run`` runs). Without them these tests skip and say
so; on a lab machine with vcan0 the vcan tests also run directly: ``pytest -m vcan``.
"""

from __future__ import annotations

import shlex
import xml.etree.ElementTree as ET

import pytest
from vm import guest

pytestmark = [pytest.mark.guest, pytest.mark.timeout(1200)]


@pytest.fixture(scope="module")
def kernel() -> guest.Kernel:
    try:
        return guest.check_available()
    except guest.GuestUnavailable as exc:
        pytest.skip(f"no QEMU guest: {exc}")


def junit_counts(path) -> dict[str, int]:
    suite = ET.parse(path).getroot()
    suite = suite if suite.tag == "testsuite" else suite.find("testsuite")
    assert suite is not None
    return {key: int(suite.get(key, "0")) for key in ("tests", "failures", "errors", "skipped")}


def vcan_selection(session: pytest.Session) -> list[str]:
    """The vcan tests this session collected (their node ids, so the guest imports only their
    modules), or the whole suite's vcan tests when it collected none (a run of this file alone)."""
    ids = [item.nodeid for item in session.items if item.get_closest_marker("vcan")]
    return ids or ["tests"]


def test_every_vcan_test_passes_on_socketcan_vcan0_in_a_qemu_guest(kernel, tmp_path, request):
    result = guest.run(
        "pytest -m vcan -p no:cacheprovider --basetemp=/tmp/pytest -o junit_family=xunit2"
        " --junitxml=/scratch/vcan.xml -q -rfEs --durations=5 " + shlex.join(vcan_selection(request.session)),
        guest=guest.Guest(kernel=kernel),
        scratch=tmp_path,
        timeout=1000,
    )
    junit = tmp_path / "vcan.xml"
    assert result.exit_code == 0 and junit.exists(), (
        f"guest exit code {result.exit_code} after {result.wall_s:.0f} s:\n{result.tail(120)}"
    )
    counts = junit_counts(junit)
    print(f"guest: {counts} in {result.wall_s:.0f} s", result.tail(12), sep="\n")
    assert counts["skipped"] == 0, result.tail(60)
    assert counts["tests"] >= 48 and counts["failures"] == counts["errors"] == 0, counts
