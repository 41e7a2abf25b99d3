"""The tests that need a kernel this machine lacks, run in a QEMU guest (``tests/vm/``).

Every ``vcan`` test (SocketCAN on a real vcan0: the CAN rigs of ``test_can_drivers.py``,
``test_drive_safety.py``, ``test_sim_epos.py``, and the cross-process HIL of ``test_hil_vcan.py``)
runs with pytest inside the guest; none may skip there.

The agent's unit under Debian's systemd boots in the same kind of guest
(``tests/vm/systemd_guest.py`` sets it up, ``tests/vm/systemd_checks.py`` drives ``systemctl`` in
it): READY and the watchdog, a clean stop at speed, a hung agent killed by the watchdog and
restarted, a killed one restarted, any boot order (a follower up a minute before its leader
waits, and the fleet starts on the operator's command), a bad configuration not retried (marked ``systemd``:
``pytest -m systemd tests/test_guest.py`` runs it alone).

Both run first, one after the other on one of the suite's two workers, while the other worker
runs the rest (``tests/conftest.py``); the vcan guest has one CPU, so that the other is that
worker's.

They need ``qemu-system-x86``, ``linux-image-amd64`` and ``busybox-static`` (Debian;
``tests/vm/install-packages.sh``, which ``.ci/run`` runs). Without them these tests skip and say
so; on a lab machine with vcan0 the vcan tests also run directly: ``pytest -m vcan``.
"""

from __future__ import annotations

import json
import os
import shlex
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from vm import guest, systemd_guest

from robot_agent.control.compiled import cache_dir

pytestmark = [pytest.mark.guest, pytest.mark.timeout(2100), pytest.mark.xdist_group("qemu")]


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


def test_the_host_reference_is_measured_before_the_workers_start(kernel, monkeypatch):
    """The guest's slowness factor divides by the host's time for the same workload; beside one
    of the other worker's agent tests that time was 31-54 ms instead of 17-25 ms, which would
    make the factor 3.3-5.7 instead of 8.5-12.7 and every scaled bound of the guest's CAN tests
    a half to a third as long as it should be."""
    if os.environ.get("PYTEST_XDIST_WORKER"):  # this run's controller measured it for us
        assert float(os.environ[guest.HOST_REFERENCE_ENV]) > 0.0
    monkeypatch.delenv(guest.HOST_REFERENCE_ENV, raising=False)
    guest.remember_host_reference()  # what the controller's pytest_xdist_setupnodes calls
    measured = float(os.environ[guest.HOST_REFERENCE_ENV])
    assert 0.0 < measured < 1.0  # 100 SDO uploads: 17-25 ms on the CI machines
    assert guest.host_reference_seconds() == measured  # what the guest runner then divides by


def test_every_vcan_test_passes_on_socketcan_vcan0_in_a_qemu_guest(kernel, tmp_path, request):
    selection = vcan_selection(request.session)
    # Every test this session selected ran there; the whole suite has 50 (a run of this file alone).
    expected = 50 if selection == ["tests"] else len(selection)
    # The agents of the HIL test find their NMPC code compiled and the drives' dictionaries parsed:
    # this host's cache, copied to the same path in the guest (HOME is /root there too). A miss
    # only compiles or parses, as before.
    cache = cache_dir().parent
    copied = (cache,) if cache.is_dir() else ()
    # One CPU: the host's other core is for the suite's other worker. (Alone, one CPU was also
    # faster, 246 s against 263 s with two, though the HIL test's two processes took 43 s, not 31.)
    # And that CPU first: beside the other worker's agent tests the guest once ran slower than
    # the factor measured at its boot (the HIL test 58 s instead of 31-34), and a test's
    # wall-clock plausibility check failed. Nice -5 weighs it three times the host's tests.
    result = guest.run(
        f"export OMNIFORMATION_CACHE={shlex.quote(str(cache))}\n"
        "pytest -n 0 -m vcan -p no:cacheprovider --basetemp=/tmp/pytest -o junit_family=xunit2"
        " --junitxml=/scratch/vcan.xml -q -rfEs --durations=5 " + shlex.join(selection),
        guest=guest.Guest(kernel=kernel, cpus=1, nice=-5, exports=[*guest.default_exports(), *copied], copies=copied),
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
    assert counts["tests"] >= expected and counts["failures"] == counts["errors"] == 0, (counts, expected)


def operator_started(start: dict, context: str) -> None:
    """The operator's start took (perhaps at a later try: the emulated station is slow) by the
    agent that was held when it was first typed (not one restarted after a fault meanwhile), and
    no failed try was a resume the robot refused for the stop it acknowledged: that is a race of
    stops and resumes, not a slow computer."""
    assert start["returncode"] == 0, (start, context)
    assert start["same_agent"], ("the agent restarted between the tries", start.get("ended_agent_journal"), context)
    for failed in start["failed"]:
        assert "not this robot's newest stop" not in failed.get("journal", ""), (failed, context)
    print(f"operator's start: {start['tries']} tries;", [failed["output"] for failed in start["failed"]])


@pytest.mark.systemd
def test_the_agent_unit_under_systemd_in_a_qemu_guest(kernel, tmp_path):
    # One guest at a time (the xdist group of this module): beside the vcan guest both took
    # longer than one after the other (576 s against 525 s), and the vcan rigs' timing suffered
    # (slowness 43 instead of 12-17). Two CPUs: the agent's unit is pinned to one, the drives'
    # to the other (systemd_guest.py).
    systemd_guest.prebuild(tmp_path)
    result = guest.run(
        "",
        guest=guest.Guest(kernel=kernel, cpus=systemd_guest.GUEST_CPUS, copies=(Path("/etc"),)),
        mode="systemd",
        files=systemd_guest.files(),
        scratch=tmp_path,
        timeout=1800,
    )
    report = tmp_path / "systemd-checks.json"
    assert report.exists(), f"no checks after {result.wall_s:.0f} s:\n{result.tail(80)}"
    checks = json.loads(report.read_text())
    said = systemd_guest.systemd_messages(result.console)
    context = "\n".join(said) + "\n" + checks.get("journal_tail", "")[-4000:]
    print(f"systemd guest: {result.wall_s:.0f} s", json.dumps({k: v for k, v in checks.items() if k != "journal_tail"}))
    assert checks.get("done") and "error" not in checks, checks.get("error", "the guest stopped early") + context

    # READY once the loop runs, held for the operator's start: nothing turns until it comes.
    start = checks["start"]
    assert start["returncode"] == 0 and start["ActiveState"] == "active", start
    assert start["StatusText"] == "stopped_by_command", start
    assert checks["held"]["StatusText"] == "stopped_by_command" and not checks["held"]["wheels_turned"], checks
    assert checks["watchdog"]["watchdog_moved"] and checks["watchdog"]["NRestarts"] == "0", checks["watchdog"]
    operator_started(checks["operator_start"], context)

    # systemctl stop while the wheels turn: the agent quick-stops, disables the drives and exits 0
    # within TimeoutStopSec (else systemd would have killed it: Result timeout, not success).
    stop = checks["stop"]
    assert stop["moving_before"], stop
    assert (stop["returncode"], stop["Result"], stop["ExecMainStatus"]) == (0, "success", "0"), (stop, context)
    assert stop["drive_states"], f"drives not operational, SWITCH_ON_DISABLED and still: {stop}"
    # Started again after a clean stop: held again until the operator's start (any stop, clean or not).
    restart = checks["restart"]
    assert restart["returncode"] == 0 and restart["StatusText"] == "stopped_by_command", restart
    assert not checks["held_again"]["wheels_turned"], checks["held_again"]
    operator_started(checks["operator_start_again"], context)

    # SIGSTOP at speed: the drives stop by themselves, the watchdog kills the agent, a restart.
    hung = checks["sigstop"]
    assert hung["moving_before"], hung
    assert hung["drive_states"], f"drives not pre-operational, QUICK_STOP_ACTIVE and still: {hung}"
    assert hung["restart_scheduled"], (hung, context)
    assert any("Watchdog timeout" in line for line in said), context
    assert any("Failed with result 'watchdog'" in line for line in said), context

    # SIGKILL of the restarted agent: restarted again.
    killed = checks["sigkill"]
    assert killed["restart_scheduled"], (killed, context)
    assert any("Failed with result 'signal'" in line for line in said), context

    # Any boot order: the follower first, alone for a minute: up, waiting, saying so, never restarted.
    alone = checks["follower_first"]
    assert alone["start"]["returncode"] == 0 and alone["ActiveState"] == "active", (alone, context)
    assert alone["same_process"] and alone["NRestarts"] == "0", (alone, context)
    assert "still " in alone["journal"], alone["journal"]
    # Its leader a minute later; the fleet starts on the operator's command, and the follower runs.
    assert checks["leader_later"]["returncode"] == 0, checks["leader_later"]
    fleet = checks["fleet_start"]
    assert fleet["started"], (fleet, context)
    assert fleet["follower_running"] and fleet["NRestarts"] == "0", (fleet, context)
    assert (fleet["stop_follower"], fleet["stop_leader"]) == (0, 0), fleet

    # A bad robot file: exit 2, not retried.
    bad = checks["bad_config"]
    assert bad["returncode"] != 0 and (bad["ActiveState"], bad["ExecMainStatus"]) == ("failed", "2"), (bad, context)
    assert bad["NRestarts"] == "0", (bad, context)
