"""deploy/: the systemd units, the install script, the fleet inventory and the files it makes,
CAN bring-up.

The install tests stage a whole installation under a temporary prefix. They never download:
the staged virtual environment sees this test environment's packages through a .pth file
(so pip finds every dependency installed and the build backend present), and pip runs with
PIP_NO_INDEX (the network rule: no traffic off loopback).
"""

from __future__ import annotations

import hashlib
import json
import os
import shlex
import shutil
import site
import subprocess
import sys
import time
from pathlib import Path

import pytest
from inventory_helpers import INVENTORY, made_files
from zenoh_helpers import free_port

from comms.session import SessionSettings, TlsSettings, open_session
from localization.camera import CameraModel
from robot_agent.config.camera_file import camera_file_text
from robot_agent.config.robot import load_robot_config

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy"
ROBOTS = {"omni-1": ("leader", 0), "omni-2": ("follower", 1), "omni-3": ("follower", 2)}
ADDRESSES = {"omni-1": "192.168.50.11", "omni-2": "192.168.50.12", "omni-3": "192.168.50.13"}
needs_openssl = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is not installed")


def run(command: list[str], **kwargs) -> subprocess.CompletedProcess:
    kwargs.setdefault("timeout", 240)
    return subprocess.run(command, capture_output=True, text=True, start_new_session=True, **kwargs)


def copy_source(destination: Path) -> Path:
    """The repository's files (what a checkout on a robot has), without ignored build leftovers."""
    files = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        check=True,
    ).stdout
    for name in files.decode().split("\0"):
        if name and (ROOT / name).is_file():
            target = destination / name
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, target)
    return destination


def install(source: Path, prefix: Path, *arguments: str) -> subprocess.CompletedProcess:
    environment = {**os.environ, "PIP_NO_INDEX": "1", "PIP_NO_BUILD_ISOLATION": "0"}
    return run(["bash", str(source / "deploy/install.sh"), "--prefix", str(prefix), *arguments], env=environment)


def seed_environment(prefix: Path) -> None:
    """A staged venv that sees this test environment's packages (no download, see the docstring)."""
    venv = prefix / "opt/omniformation"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=60)
    (site_packages,) = venv.glob("lib/python*/site-packages")
    (site_packages / "test-environment.pth").write_text("\n".join(site.getsitepackages()) + "\n")


def snapshot(folder: Path) -> dict[str, tuple[str, int]]:
    """Every file under ``folder`` (compiled bytecode aside): its SHA-256 and mode."""
    return {
        str(path.relative_to(folder)): (hashlib.sha256(path.read_bytes()).hexdigest(), path.stat().st_mode)
        for path in sorted(folder.rglob("*"))
        if path.is_file() and "__pycache__" not in path.parts
    }


def make_certificates(folder: Path, *members: str) -> None:
    result = run(["bash", str(DEPLOY / "fleet-certificates.sh"), str(folder), *members], timeout=60)
    assert result.returncode == 0, result.stderr


def provide_robot_files(etc: Path, name: str) -> None:
    """What the bring-up checklist adds before the first start: certificates and the camera model."""
    make_certificates(etc / "tls", f"{name}={ADDRESSES[name]}")
    (etc / "camera.toml").write_text(camera_file_text(CameraModel()))


@pytest.fixture(scope="module")
def staged(tmp_path_factory):
    """(source, prefix, output of the first run) of an installation of omni-2 under a prefix."""
    base = tmp_path_factory.mktemp("deploy")
    source = copy_source(base / "source")
    prefix = base / "stage"
    seed_environment(prefix)
    result = install(source, prefix, "--robot", "omni-2")
    assert result.returncode == 0, result.stdout + result.stderr
    return source, prefix, result.stdout


def unit_command(unit: Path, key: str, environment: dict[str, str]) -> list[str]:
    """A unit's ExecStart= command line, with ${VAR} and $VAR expanded as systemd does."""
    (line,) = [line for line in unit.read_text().splitlines() if line.startswith(f"{key}=")]
    words = shlex.split(line.split("=", 1)[1])
    expanded = []
    for word in words:
        if word.startswith("${"):  # one word, as it is
            expanded.append(environment.get(word[2:-1], ""))
        elif word.startswith("$"):  # split at whitespace: zero or more words
            expanded.extend(environment.get(word[1:], "").split())
        else:
            expanded.append(word)
    return expanded


def read_env_file(file: Path) -> dict[str, str]:
    pairs = [line.split("=", 1) for line in file.read_text().splitlines() if line and not line.startswith("#")]
    return {key: value for key, value in pairs}


# -- install.sh ---------------------------------------------------------------------------------
def test_install_creates_the_environment_units_and_configuration(staged):
    _, prefix, output = staged
    assert (prefix / "opt/omniformation/bin/omni-agent").is_file()
    for unit in ("system/omni-agent.service", "system/omni-can@.service", "network/80-can0.network"):
        assert (prefix / "etc/systemd" / unit).is_file(), unit
    etc = prefix / "etc/omniformation"
    # Which robot it is lives in robot.toml alone: agent.env carries only more options.
    assert read_env_file(etc / "agent.env") == {"OPTIONS": ""}
    # The inventory's robot file of omni-2 and its fleet file, as omni-inventory makes them.
    made = made_files(prefix.parent / "made")
    for installed, source_file in (("robot.toml", "omni-2.toml"), ("fleet.toml", "fleet.toml")):
        example = (made / source_file).read_text()
        staged_paths = example.replace("/etc/omniformation", str(etc)).replace("/opt/", f"{prefix}/opt/")
        assert (etc / installed).read_text() == staged_paths, installed
    assert not (etc / "station.toml").exists() and not (etc / "zenoh-router.json5").exists()
    assert (etc / "tls").is_dir()
    # The staged unit points into the prefix, not at the real /opt and /etc.
    unit = (prefix / "etc/systemd/system/omni-agent.service").read_text()
    assert f"{prefix}/opt/omniformation/bin/omni-agent" in unit and " /etc/omniformation" not in unit
    assert "skipped under --prefix: the system user" in output
    installed = prefix / "etc/sysusers.d/omniformation.conf"
    assert installed.read_text() == (DEPLOY / "systemd/omniformation-sysusers.conf").read_text()


def test_the_sysusers_file_makes_the_agents_user_in_the_camera_group(tmp_path):
    """What ``systemd-sysusers`` makes of it, in a root of the test's own (its /etc/passwd and
    /etc/group; nothing of this machine's)."""
    (tmp_path / "etc").mkdir()
    result = run(["systemd-sysusers", f"--root={tmp_path}", str(DEPLOY / "systemd/omniformation-sysusers.conf")])
    assert result.returncode == 0, result.stdout + result.stderr

    def entry(file: str, name: str) -> list[str]:
        (line,) = [line for line in (tmp_path / "etc" / file).read_text().splitlines() if line.startswith(name + ":")]
        return line.split(":")

    user = entry("passwd", "omni")
    assert (user[5], user[6]) == ("/var/lib/omniformation", "/usr/sbin/nologin")
    assert int(user[2]) < 1000  # a system user
    assert "omni" in entry("group", "video")[3].split(",")
    unit = (DEPLOY / "systemd/omni-agent.service").read_text()
    assert "User=omni" in unit and "Group=omni" in unit  # the user the unit runs as


def test_a_second_install_changes_nothing(staged):
    source, prefix, _ = staged
    before = snapshot(prefix)
    result = install(source, prefix)  # no --robot: an update keeps the configuration
    assert result.returncode == 0, result.stderr
    assert "nothing to change" in result.stdout
    assert snapshot(prefix) == before


def test_the_configuration_of_the_lab_is_never_overwritten(staged):
    source, prefix, _ = staged
    robot = prefix / "etc/omniformation/robot.toml"
    edited = robot.read_text() + "# edited by the lab\n"
    robot.write_text(edited)
    result = install(source, prefix, "--robot", "omni-1")
    assert result.returncode == 0, result.stderr
    assert robot.read_text() == edited
    assert "[robot]\nid = 1 " in robot.read_text()  # still omni-2's file
    assert f"kept {robot}" in result.stdout


def test_reconfigure_puts_the_inventorys_files_over_the_installed_ones_and_keeps_them(tmp_path):
    """The inventory changed (a robot added: every peer's connect list and the members change):
    --reconfigure installs the files made now; the ones before stay beside them as FILE.old."""
    source = copy_source(tmp_path / "source")
    prefix = tmp_path / "stage"
    seed_environment(prefix)
    assert install(source, prefix, "--robot", "omni-2").returncode == 0
    etc = prefix / "etc/omniformation"
    made = (etc / "robot.toml").read_text()
    (etc / "robot.toml").write_text(made + "# edited by the lab\n")
    result = install(source, prefix, "--robot", "omni-2", "--reconfigure")
    assert result.returncode == 0, result.stdout + result.stderr
    assert (etc / "robot.toml").read_text() == made
    assert (etc / "robot.toml.old").read_text() == made + "# edited by the lab\n"
    assert f"replace {etc / 'robot.toml'} (the one before: {etc / 'robot.toml'}.old)" in result.stdout
    assert not (etc / "fleet.toml.old").exists()  # unchanged: nothing to keep
    refused = install(source, prefix, "--reconfigure")
    assert refused.returncode == 2 and "--reconfigure: say which robot" in refused.stderr


def test_a_dry_run_changes_nothing(tmp_path):
    prefix = tmp_path / "stage"
    result = install(ROOT, prefix, "--robot", "omni-1", "--dry-run")
    assert result.returncode == 0, result.stderr
    assert "would run:" in result.stdout and "would install" in result.stdout
    assert not prefix.exists()


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (
            ["--robot", "omni-7"],
            f"--robot omni-7: {INVENTORY}: no robot 'omni-7' (the robots: omni-1, omni-2, omni-3)",
        ),
        (["--robot", "base"], "--robot base: " + f"{INVENTORY}: no robot 'base'"),
        (["--robot", "../deploy/fleet"], "no robot '../deploy/fleet'"),
        (["--station", "basement"], f"--station basement: {INVENTORY}: no station 'basement' (the stations: base)"),
        (["--robot", "omni-1", "--inventory", "/nowhere/inventory.toml"], "/nowhere/inventory.toml: file not found"),
        (["--robot", "omni-1", "--station", "base"], "a computer is one robot or a station, not both"),
        (["--frobnicate"], "unknown argument '--frobnicate'"),
        ([], "first install: say which robot this is: --robot NAME, one of: omni-1 omni-2 omni-3 (or --station NAME)"),
    ],
)
def test_install_rejects_bad_arguments_in_one_line(tmp_path, arguments, message):
    result = install(ROOT, tmp_path / "stage", *arguments, *([] if arguments else ["--dry-run"]))
    assert result.returncode == 2
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_a_station_install_gives_omni_fleet_its_station_file(tmp_path):
    """--station: the package, the station's files from the inventory, no agent units, and an
    omni-fleet that finds the station file without --config."""
    source = copy_source(tmp_path / "source")
    prefix = tmp_path / "stage"
    seed_environment(prefix)
    result = install(source, prefix, "--station", "base")
    assert result.returncode == 0, result.stdout + result.stderr
    etc = prefix / "etc/omniformation"
    assert sorted(path.name for path in etc.iterdir()) == ["fleet.toml", "station.toml", "tls", "zenoh-router.json5"]
    assert not (prefix / "etc/systemd").exists() and not (prefix / "etc/sysusers.d").exists()
    assert f"{etc}/tls/base.pem" in (etc / "zenoh-router.json5").read_text()  # the staged paths
    environment = {key: value for key, value in os.environ.items() if key != "OMNIFORMATION_CONFIG"}
    listed = run([str(prefix / "usr/local/bin/omni-fleet"), "access-control"], env=environment, timeout=120)
    assert listed.returncode == 0, listed.stdout + listed.stderr
    subjects = [subject["id"] for subject in json.loads(listed.stdout)["subjects"]]
    assert subjects == ["omni-1", "omni-2", "omni-3", "base"]
    assert (prefix / "opt/omniformation/share/foxglove-layout.json").is_file()
    checked = run([str(prefix / "usr/local/bin/omni-inventory"), "--inventory", str(INVENTORY), "check"], timeout=120)
    assert checked.returncode == 0 and "3 robots, formation 'paper'" in checked.stdout, checked.stdout + checked.stderr
    again = install(source, prefix)  # an update of a station stays a station's
    assert again.returncode == 0 and "nothing to change" in again.stdout, again.stdout + again.stderr


# -- the units ----------------------------------------------------------------------------------
@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_systemd_accepts_every_unit(staged, tmp_path):
    _, prefix, _ = staged
    units = prefix / "etc/systemd/system"
    instance = tmp_path / "omni-can@can0.service"  # a template is verified through an instance
    shutil.copy(units / "omni-can@.service", instance)
    for unit in (units / "omni-agent.service", instance):
        result = run(["systemd-analyze", "verify", str(unit)], timeout=60)
        assert result.returncode == 0, f"{unit.name}: {result.stdout}{result.stderr}"
        assert not result.stderr.strip(), result.stderr


def test_the_unit_asks_for_what_the_agent_does():
    unit = (DEPLOY / "systemd/omni-agent.service").read_text()
    settings = dict(line.split("=", 1) for line in unit.splitlines() if "=" in line and not line.startswith("#"))
    assert settings["Type"] == "notify" and settings["WatchdogSec"] == "2s"
    assert settings["Restart"] == "on-failure" and settings["RestartPreventExitStatus"] == "2"
    assert settings["KillSignal"] == "SIGTERM" and settings["EnvironmentFile"] == "/etc/omniformation/agent.env"
    assert "AF_CAN" in settings["RestrictAddressFamilies"] and "char-video4linux" in settings["DeviceAllow"]
    assert "--lock-memory" in settings["ExecStart"] and settings["LimitMEMLOCK"] == "infinity"
    # The agent checks its configuration itself and exits 2, which RestartPreventExitStatus=2
    # does not retry. A failing ExecStartPre= would be retried: systemd applies that setting to
    # the main process only (the guest's systemd test saw it restart every RestartSec).
    assert "ExecStartPre" not in settings


@needs_openssl
def test_the_installed_unit_command_lines_are_accepted_by_the_agent(staged):
    _, prefix, _ = staged
    etc = prefix / "etc/omniformation"
    provide_robot_files(etc, "omni-2")
    unit = prefix / "etc/systemd/system/omni-agent.service"
    environment = read_env_file(etc / "agent.env")
    start = unit_command(unit, "ExecStart", environment)
    assert start[0] == str(prefix / "opt/omniformation/bin/omni-agent")
    result = run([*start, "--check"], timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    # The unit's robot: the file's id, its role from it, held until the operator's start.
    assert "omni-2 (robot id 1) as follower, fleet 'lab', held until the start command" in result.stdout
    assert "socketcan:can0" in result.stdout and "TLS mutual" in result.stdout


@needs_openssl
def test_the_agent_refuses_to_start_without_its_camera_calibration(staged, tmp_path):
    _, prefix, _ = staged
    folder = made_files(tmp_path / "etc")
    make_certificates(folder / "tls", "omni-2=192.168.50.12")  # everything but camera.toml
    result = run(
        [*(str(prefix / "opt/omniformation/bin/omni-agent"), "--config", str(folder / "omni-2.toml")), "--check"],
        timeout=120,
    )
    assert result.returncode == 2
    assert result.stderr.strip() == (
        f"omni-agent: {folder / 'omni-2.toml'}: camera.model: {folder / 'camera.toml'}: file not found"
    )


def test_the_can_network_files_set_the_bitrate_and_the_restart():
    network = (DEPLOY / "systemd/80-can0.network").read_text()
    assert "Name=can0" in network and "BitRate=1000000" in network and "RestartSec=100ms" in network
    assert "RequiredForOnline=no" in network
    assert "TransmitQueueLength=10\n" in (DEPLOY / "systemd/80-can.link").read_text()
    oneshot = (DEPLOY / "systemd/omni-can@.service").read_text()
    assert "bitrate 1000000 restart-ms 100" in oneshot and "txqueuelen 10 up" in oneshot


# -- the inventory's robots ---------------------------------------------------------------------
@needs_openssl
@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_every_robot_file_the_inventory_makes_loads_and_validates(tmp_path, name):
    folder = made_files(tmp_path / "etc")
    role, slot = ROBOTS[name]
    provide_robot_files(folder, name)
    config = load_robot_config(folder / f"{name}.toml")
    assert config.name == name and config.fleet.formation.name == "paper"
    assert config.comms.tls is not None and config.comms.tls.mutual and not config.comms.multicast_scouting
    assert config.comms.listen == (f"tls/{ADDRESSES[name]}:7447",)
    others = {f"tls/{address}:7447" for other, address in ADDRESSES.items() if other != name}
    assert set(config.comms.connect) == others
    assert config.drives.can == "socketcan:can0" and config.drives.node_ids == (1, 2, 3)
    # Table I's column of its role, the file naming none (the agent takes it from the id).
    from robot_agent.config.robot import with_role_weights

    table_i = {0: ((1.0,) * 3, (0.1,) * 3), 1: ((1.0,) * 3, (0.2,) * 3), 2: ((0.5,) * 3, (0.1,) * 3)}
    weights = with_role_weights(config, slot).control.weights
    assert (weights.q, weights.r) == table_i[slot]
    assert config.camera.model_file == folder / "camera.toml"
    assert (slot == 0) == (role == "leader")
    # One number per robot: the file's id is its slot, and every tool takes that one.
    assert config.id == slot
    from tools import doctor

    checked, detail = doctor.load_checked(folder / f"{name}.toml")
    assert checked.id == slot
    assert f"{role} in slot {slot}" in detail
    from robot_agent import cli

    assert cli.main(["--config", str(folder / f"{name}.toml"), "--check"]) == 0


@needs_openssl
def test_the_station_file_joins_every_robot(tmp_path):
    from tools.fleet import load_station_config

    folder = made_files(tmp_path / "etc")
    make_certificates(folder / "tls", "base=192.168.50.1")
    station = load_station_config(folder / "base.toml")
    assert station.fleet == "lab" and station.comms.listen == ()
    assert set(station.comms.connect) == {f"tls/{address}:7447" for address in ADDRESSES.values()}


def test_the_zenoh_router_file_is_a_valid_zenoh_configuration(tmp_path):
    from comms.session import zenoh_config

    # Read through the agent's own loader (which then sets peer mode and the endpoints itself).
    router = made_files(tmp_path) / "zenoh-router.json5"
    config = zenoh_config(SessionSettings(config_file=router))
    assert '["tls/192.168.50.1:7447"]' in router.read_text()  # the first station's address
    assert config.get_json("transport/link/tls/enable_mtls") == "true"
    assert config.get_json("transport/link/tls/root_ca_certificate") == '"/etc/omniformation/tls/fleet-ca.pem"'
    assert config.get_json("scouting/multicast/enabled") == "false"


@needs_openssl
def test_fleet_certificates_connect_two_members_over_mutual_tls(tmp_path):
    make_certificates(tmp_path, "omni-1=127.0.0.1", "omni-2=127.0.0.1")
    again = run(["bash", str(DEPLOY / "fleet-certificates.sh"), str(tmp_path), "omni-1=127.0.0.1"], timeout=60)
    assert again.returncode == 0 and "kept" in again.stdout
    port = free_port()
    tls = {
        name: TlsSettings(tmp_path / "fleet-ca.pem", tmp_path / f"{name}.pem", tmp_path / f"{name}.key")
        for name in ("omni-1", "omni-2")
    }
    first = open_session(SessionSettings(listen=(f"tls/127.0.0.1:{port}",), tls=tls["omni-1"]))
    try:
        second = open_session(SessionSettings(connect=(f"tls/127.0.0.1:{port}",), tls=tls["omni-2"]))
        try:
            received = []
            first.declare_subscriber("omni/lab/test", lambda sample: received.append(sample.payload.to_bytes()))
            publisher = second.declare_publisher("omni/lab/test")
            for _ in range(100):  # up to 5 s for the link to come up
                publisher.put(b"hello")
                if received:
                    break
                time.sleep(0.05)
            assert received and received[0] == b"hello"
        finally:
            second.close()
    finally:
        first.close()


# -- vcan.sh ------------------------------------------------------------------------------------
def test_vcan_script_creates_vcan0_or_says_why_it_cannot():
    result = run(["bash", str(DEPLOY / "vcan.sh")], timeout=60)
    if Path("/sys/class/net/vcan0").exists():
        assert result.returncode == 0 and "vcan0 is up" in result.stdout
    else:
        assert result.returncode == 1
        message = result.stderr.strip()
        assert "no CAN support" in message or "needs root" in message
        assert len(message.splitlines()) == 1
