"""The files that turn the test guest into a robot under Debian's systemd (``tests/test_guest.py``).

:func:`files` returns the scratch files of a ``guest.run(mode="systemd")``: ``prepare-root.sh``,
which runs in the guest's root (a tmpfs, with a writable copy of the host's ``/etc``) before
``switch_root`` into systemd, and what it installs:

* the project's ``deploy/systemd/omni-agent.service``, unchanged, plus a drop-in with what the
  guest must change: ``User=root`` and ``ProtectHome=no`` (the test's Python lives under /root,
  which an ``omni`` user cannot read and ProtectHome hides), ``TimeoutStartSec`` (start-up
  is about 27 times slower than on the host), ``CPUAffinity=0`` (its real-time loop, which
  never sleeps under emulation, starved everything else on both CPUs) and ``WatchdogSec``
  (:data:`GUEST_WATCHDOG_S`: one emulated cycle outlasted the robot's 2 s); the stop timeout,
  the scheduling policy and the hardening are the robot's;
* ``/opt/omniformation/bin``: the running virtual environment's (where ``install.sh`` puts it);
* ``/etc/omniformation``: a leader's robot file on ``socketcan:can0`` (a vcan interface named as
  on the robot, so the unit's ``BindsTo=`` its device works unchanged), Zenoh on loopback, alone
  (``wait_for_followers = false``), also as ``leader.toml`` with its camera at
  :data:`LEADER_CAMERA_HZ` (the boot-order check runs it beside the unit, ``--sim``, on the
  guest's third CPU); ``agent.env`` with ``OPTIONS=--hil``; ``station.toml`` for the operator's
  ``omni-fleet start`` on loopback; and the fleet file, whose network limits are loosened for a
  computer this slow (:data:`SLOW_NETWORK`);
* ``/scratch/follower.toml``: follower 1's robot file on can0, connecting to the leader on
  loopback, which the boot-order check makes the unit's robot;
* ``omni-drives.service``: the simulated EPOS4 drives on can0 (``python -m drivers.sim``), their
  status lines (and their log) in ``/scratch/omni-drives.log``, on the second CPU (the agent
  has the first, the boot-order check's leader the third);
* ``omni-guest-checks.service``: ``tests/vm/systemd_checks.py`` after boot, then poweroff;
* ``/var/cache/omniformation``: the leader's and the follower's NMPC code, compiled on the host,
  and the drives' parsed dictionaries (:func:`prebuild`).
  The agent's first start compiles it (about 2 s on a robot's computer); under emulation that
  took longer than the unit's TimeoutStartSec (60 s), and systemd killed the compiler.

The host's units that a robot would not run in a test (timers, getty, postgresql, ...) are left out
of the copy's ``*.wants`` so the guest boots quickly.

By hand (about 10 minutes under emulation; prints what the checks saw, as JSON)::

    python tests/vm/systemd_guest.py [--keep]
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import tomli_w

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # the tests' helpers, when run as a script
from agent_helpers import bench_leader_text, bench_robot_text  # noqa: E402

PROJECT = HERE.parent.parent
HEARTBEAT_TIMEOUT_MS = 5000  # the most a robot file may say: the guest's loop is about 15 times slower
SDO_TIMEOUT_MS = 5000  # the drives' process and the agent share the guest's slow CPU: 500 ms timed out
GUEST_SLOWNESS = 30.0  # the file is written before the guest boots and measures itself: 15-35 seen

# The guest's watchdog [s]. A cycle of the emulated loop takes up to a second, and on a busy host
# (CI) one took longer than the robot's WatchdogSec=2s right after the operator's start: systemd
# killed an agent that was only slow, the start was lost and the robot restarted. Five times the
# robot's is still a hang to systemd (the SIGSTOP check), 8 s later.
GUEST_WATCHDOG_S = 10

DROP_IN = f"""\
# The test guest: its Python is under /root (not readable by an omni user, hidden by ProtectHome),
# and it starts Python programs about 27 times slower than its host (under TCG): READY comes
# 40 s after the start there, 90 s when the host is busy: past the unit's 60 s.
# The agent keeps the unit's SCHED_FIFO, on the first CPU only: under emulation its loop never
# sleeps, and at real-time priority on both CPUs it starved the simulated drives (which on a robot
# are hardware of their own), systemd and this test's checks.
# A cycle there takes up to a second, once more than the robot's WatchdogSec=2s (a busy host).
[Service]
User=root
Group=root
ProtectHome=no
TimeoutStartSec=900
CPUAffinity=0
WatchdogSec={GUEST_WATCHDOG_S}s
"""

DRIVES_UNIT = """\
[Unit]
Description=simulated EPOS4 drives on can0 (the test guest's bench)
BindsTo=sys-subsystem-net-devices-can0.device
After=sys-subsystem-net-devices-can0.device
Before=omni-agent.service

[Service]
ExecStart={python} -m drivers.sim --can socketcan:can0 --status 0.05 --log-level INFO
CPUAffinity=1
WorkingDirectory={project}
StandardOutput=file:/scratch/omni-drives.log
Environment=PYTHONUNBUFFERED=1 OMNIFORMATION_CACHE=/var/cache/omniformation

[Install]
WantedBy=multi-user.target
"""

CHECKS_UNIT = """\
[Unit]
Description=the omni-agent unit's checks (tests/vm/systemd_checks.py)
After=multi-user.target omni-drives.service

[Service]
Type=oneshot
CPUAffinity=1
# Below the simulated drives on their CPU: the operator's station that the checks start there
# (Python 27 times slower under emulation) starved them until the follower's agent found no
# TxPDO for 5 s and faulted (CI, a busy host).
CPUWeight=10
Nice=10
ExecStart={python} {project}/tests/vm/systemd_checks.py
ExecStopPost=/usr/bin/systemctl --no-block poweroff
WorkingDirectory={project}
TimeoutStartSec=2700
StandardOutput=journal+console

[Install]
WantedBy=multi-user.target
"""


LEADER_CAMERA_HZ = 3.0
GUEST_CPUS = 3  # the agent; the simulated drives (and the checks); the station, then the late leader
LEADER_LISTEN = "tcp/127.0.0.1:7447"
FOLLOWER_LISTEN = "tcp/127.0.0.1:7448"
# The operator's station on the guest's loopback (omni-fleet start), connecting to each robot
# (Zenoh peers do not relay for each other).
STATION_FILE = f'fleet = "fleet.toml"\noperator_id = 200\n[comms]\nconnect = ["{LEADER_LISTEN}", "{FOLLOWER_LISTEN}"]\n'
# The fleet's network limits on a computer 15-35 times slower than a robot's, where a leader's
# cycle (and so its plans) comes about once a second and one clock exchange between two Python
# processes takes longer than the 50 ms a robot allows: the boot-order check is about waiting
# for a late peer, not about a slow link, whose limits tests/test_impaired_link.py checks.
SLOW_NETWORK = {
    "plan_timeout_s": 10.0,
    "max_future_s": 2.0,
    "command_max_age_s": 60.0,
    "clock_max_round_trip_ms": 1000.0,
    "clock_max_jump_ms": 5000.0,
    "clock_max_drift_ppm": 100_000.0,
}


def robot_file() -> str:
    return bench_leader_text(
        "socketcan:can0", HEARTBEAT_TIMEOUT_MS, SDO_TIMEOUT_MS, listen=(LEADER_LISTEN,), slowness=GUEST_SLOWNESS
    )


def leader_file() -> str:
    """The unit's leader file for the boot-order check's leader (``--sim``), its simulated camera at
    :data:`LEADER_CAMERA_HZ`: its render and extraction at 30 Hz alone would take more than the
    guest's CPU (the step is about waiting for a late peer, not about localization)."""
    table = tomllib.loads(robot_file())
    table["camera"] = {**table.get("camera", {}), "rate_hz": LEADER_CAMERA_HZ}
    return tomli_w.dumps(table)


def follower_file() -> str:
    """Follower 1 on the unit's can0 drives, connecting to the leader on loopback."""
    return bench_robot_text(
        1, "socketcan:can0", HEARTBEAT_TIMEOUT_MS, SDO_TIMEOUT_MS, (FOLLOWER_LISTEN,), (LEADER_LISTEN,), GUEST_SLOWNESS
    )


def fleet_file() -> str:
    """``examples/fleet.toml`` with :data:`SLOW_NETWORK`."""
    table = tomllib.loads((PROJECT / "examples/fleet.toml").read_text())
    table["network"] = {**table.get("network", {}), **SLOW_NETWORK}
    return tomli_w.dumps(table)


PREBUILD = """
import sys
from drivers.epos_settings import DEFAULT_DCF
from drivers.object_dictionary import load_dictionary
from robot_agent.config.robot import load_robot_config, with_role_weights
from robot_agent.control import FollowerMPC, LeaderMPC
leader = with_role_weights(load_robot_config(sys.argv[1]), 0)
LeaderMPC(leader.fleet.path, leader.control)
FollowerMPC(with_role_weights(load_robot_config(sys.argv[2]), 1).control)
for node in leader.drives.node_ids:
    load_dictionary(DEFAULT_DCF, node)
"""


def prebuild(folder: Path) -> Path:
    """Compile the guest leader's and follower's NMPC code and parse the drives' dictionaries
    into ``folder/cache`` (its cache root) on this host."""
    (folder / "prebuild").mkdir(exist_ok=True)
    (folder / "prebuild/robot.toml").write_text(robot_file())
    (folder / "prebuild/follower.toml").write_text(follower_file())
    (folder / "prebuild/fleet.toml").write_text(fleet_file())
    cache = folder / "cache"
    files = [str(folder / "prebuild/robot.toml"), str(folder / "prebuild/follower.toml")]
    subprocess.run([sys.executable, "-c", PREBUILD, *files],
                   env={**os.environ, "OMNIFORMATION_CACHE": str(cache)}, check=True, timeout=300)  # fmt: skip
    return cache


def prepare_root() -> str:
    python = shlex.quote(sys.executable)
    venv_bin = shlex.quote(str(Path(sys.executable).parent))
    unit = shlex.quote(str(PROJECT / "deploy/systemd/omni-agent.service"))
    return f"""set -eu
systemd=/etc/systemd/system
rm -f $systemd/*.wants/* $systemd/dbus-org.freedesktop.timesync1.service
mkdir -p $systemd/multi-user.target.wants $systemd/omni-agent.service.d /etc/omniformation /opt/omniformation
mkdir -p /var/log /var/lib /var/cache /var/tmp
cp -a /scratch/cache /var/cache/omniformation
ln -sfn {venv_bin} /opt/omniformation/bin
cp {unit} $systemd/omni-agent.service
cp /scratch/guest.conf $systemd/omni-agent.service.d/guest.conf
cp /scratch/omni-drives.service /scratch/omni-guest-checks.service $systemd/
ln -s $systemd/omni-drives.service $systemd/multi-user.target.wants/
ln -s $systemd/omni-guest-checks.service $systemd/multi-user.target.wants/
cp /scratch/robot.toml /etc/omniformation/robot.toml
cp /scratch/leader.toml /etc/omniformation/leader.toml
cp /scratch/fleet.toml /etc/omniformation/fleet.toml
cp /scratch/station.toml /etc/omniformation/station.toml
printf 'OPTIONS=--hil\\n' > /etc/omniformation/agent.env
: > /etc/machine-id
ln -sf /lib/systemd/system/multi-user.target $systemd/default.target
test -x {python}
"""


def drop_in() -> str:
    """:data:`DROP_IN`, plus the project and Python directories that lie under /tmp (a CI
    checkout, say) bound into the agent's mount namespace: the unit's PrivateTmp gives it a /tmp
    of its own, where they would be missing (the start failed with status 203/EXEC)."""
    wanted = {PROJECT, Path(sys.prefix).resolve(), Path(sys.base_prefix).resolve()}
    under_tmp = sorted(path for path in wanted if path.is_relative_to("/tmp"))
    outermost = [path for path in under_tmp if not any(path != o and path.is_relative_to(o) for o in under_tmp)]
    if not outermost:
        return DROP_IN
    return DROP_IN + "BindReadOnlyPaths=" + " ".join(str(path) for path in outermost) + "\n"


def files() -> dict[str, str]:
    """The scratch files (name → text); :func:`prebuild` must have filled ``cache`` beside them."""
    values = {"python": sys.executable, "project": PROJECT}
    return {
        "prepare-root.sh": prepare_root(),
        "guest.conf": drop_in(),
        "omni-drives.service": DRIVES_UNIT.format(**values),
        "omni-guest-checks.service": CHECKS_UNIT.format(**values),
        "robot.toml": robot_file(),
        "leader.toml": leader_file(),
        "follower.toml": follower_file(),
        "fleet.toml": fleet_file(),
        "station.toml": STATION_FILE,
    }


ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


def systemd_messages(console: str, unit: str = "omni-agent.service") -> list[str]:
    """What systemd itself said about ``unit`` on the guest's console (its log target there),
    oldest first: "Watchdog timeout", "Failed with result ...", "Scheduled restart job", ..."""
    lines = (ANSI.sub("", line).strip() for line in console.splitlines())
    return [line for line in lines if line.startswith(f"{unit}: ")]


def main() -> int:
    import argparse
    import json
    import tempfile

    from vm import guest

    parser = argparse.ArgumentParser(description="the agent's unit under systemd in the test guest")
    parser.add_argument("--keep", action="store_true", help="keep the scratch directory and print its path")
    args = parser.parse_args()
    scratch = Path(tempfile.mkdtemp(prefix="omni-systemd-guest-"))
    prebuild(scratch)
    result = guest.run("", guest=guest.Guest(cpus=GUEST_CPUS, copies=(Path("/etc"),)), mode="systemd", files=files(),
                       scratch=scratch, timeout=1800, echo=True)  # fmt: skip
    report = scratch / "systemd-checks.json"
    print(report.read_text() if report.exists() else f"no checks after {result.wall_s:.0f} s")
    print(f"guest: {result.wall_s:.0f} s; scratch {scratch}" if args.keep else f"guest: {result.wall_s:.0f} s")
    if not args.keep:
        shutil.rmtree(scratch, ignore_errors=True)
    checks = json.loads(report.read_text()) if report.exists() else {}
    return 0 if checks.get("done") and "error" not in checks else 1


if __name__ == "__main__":
    sys.exit(main())
