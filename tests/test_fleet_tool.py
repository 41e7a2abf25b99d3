"""omni-fleet: status and commands against running agents (simulated hardware, loopback Zenoh)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tomllib

import pytest
from agent_helpers import EXAMPLES, configs, sim_agent
from zenoh_helpers import free_port

from comms.session import SessionSettings
from tools import fleet


def edit(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def omni_fleet(config, *arguments: str, env: dict | None = None) -> subprocess.CompletedProcess:
    """``omni-fleet --config CONFIG ARGUMENTS`` (``config`` None: no --config)."""
    given = ["--config", str(config)] if config is not None else []
    return subprocess.run(
        [sys.executable, "-m", "tools.fleet", *given, *arguments],
        capture_output=True,
        text=True,
        timeout=60,
        start_new_session=True,
        env={**os.environ, **(env or {})},
    )


@pytest.fixture
def fleet_running(tmp_path):
    """A leader and follower 1 running (simulated), with their robot files, in a full mesh as
    on the robots (deploy/robots): each listens on its own port and the leader connects to the
    follower too, so a tool beside either one reaches both."""
    leader, follower = configs(tmp_path)
    port = free_port()
    leader.write_text(edit(leader.read_text(), "connect = []", f'connect = ["tcp/127.0.0.1:{port}"]'))
    follower.write_text(edit(follower.read_text(), "listen = []", f'listen = ["tcp/127.0.0.1:{port}"]'))
    processes = [sim_agent("leader", 0, leader, "--duration", "40")]
    processes.append(sim_agent("follower", 1, follower, "--duration", "40"))
    try:
        for process in processes:  # wait until each one's control loop runs
            for line in process.stdout:
                if "-> running" in line or "-> waiting_for_leader" in line:
                    break
        yield leader, follower
    finally:
        for process in processes:
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGKILL)
            process.wait(10)
            process.stdout.close()


def test_status_commands_and_confirmations(fleet_running):
    leader, follower = fleet_running
    # From the follower's robot file: the tool runs beside that robot's agent (listening on nothing).
    status = omni_fleet(follower, "status", "--once", "--wait", "3")
    assert status.returncode == 0, status.stderr
    lines = status.stdout.splitlines()
    assert any(line.startswith("robot 0  leader") for line in lines), status.stdout
    assert any(line.startswith("robot 1  follower") for line in lines), status.stdout
    # For scripts: one JSON document; --config after the command, or from $OMNIFORMATION_CONFIG.
    for config, arguments, env in (
        (None, ("status", "--json", "--wait", "2", "--config", str(follower)), None),
        (None, ("status", "--json", "--wait", "2"), {"OMNIFORMATION_CONFIG": str(follower)}),
    ):
        document = omni_fleet(config, *arguments, env=env)
        assert document.returncode == 0, document.stderr
        robots = {robot["id"]: robot for robot in json.loads(document.stdout)["robots"]}
        assert robots[0]["state"]["role"] == "leader" and robots[1]["state"]["role"] == "follower"
        assert not robots[0]["gone"] and len(robots[0]["state"]["pose"]) == 3

    stop = omni_fleet(leader, "estop", "--wait", "5")
    assert stop.returncode == 0, stop.stdout + stop.stderr
    assert "robot 0: stopped_by_command" in stop.stdout and "robot 1: stopped_by_command" in stop.stdout

    # A robot is no operator: its resume is refused (only the fleet's operator ids resume) ...
    refused = omni_fleet(follower, "resume", "--robot", "0", "--wait", "2")
    assert refused.returncode == 1
    assert refused.stderr.strip().splitlines() == [
        "omni-fleet: sender id 1 is not among the fleet's [network] operators [200]: "
        "the robots will refuse this resume",
        "omni-fleet: robot 0 did not confirm resume within 2 s",
    ]
    # ... a station's is taken.
    station = leader.parent / "station.toml"
    connect = json.dumps(tomllib.loads(leader.read_text())["comms"]["listen"])  # TOML's arrays of strings are JSON's
    station.write_text(f'fleet = "fleet.toml"\noperator_id = 200\n[comms]\nconnect = {connect}\n')
    resume = omni_fleet(station, "resume", "--robot", "0", "--wait", "5")
    assert resume.returncode == 0, resume.stdout + resume.stderr
    assert resume.stdout.startswith("robot 0: ") and "robot 1" not in resume.stdout

    absent = omni_fleet(station, "stop", "--robot", "7", "--wait", "1")
    assert absent.returncode == 1
    assert absent.stderr.strip() == "omni-fleet: robot 7 did not confirm stop within 1 s"


def test_stop_and_resume_need_the_time_master(tmp_path):
    leader, _ = configs(tmp_path)
    alone = omni_fleet(leader, "resume", "--wait", "1")
    assert alone.returncode == 1
    assert alone.stderr.strip().startswith("omni-fleet: resume not sent: fleet clock: no answer from the time master")


def test_nobody_there_and_bad_input_are_one_line(tmp_path):
    leader, _ = configs(tmp_path)
    alone = omni_fleet(leader, "estop", "--wait", "0.5")
    assert alone.returncode == 1 and alone.stderr.strip() == (
        "omni-fleet: emergency_stop sent, but no robot of fleet 'lab' was heard within 0.5 s"
    )
    (tmp_path / "broken.toml").write_text("fleet = 'fleet.toml'\n[comms]\nmode = 'router'\n")
    broken = omni_fleet(tmp_path / "broken.toml", "status", "--once")
    assert broken.returncode == 2
    assert broken.stderr.startswith(f"omni-fleet: {tmp_path / 'broken.toml'}: comms.mode")
    assert len(broken.stderr.strip().splitlines()) == 1
    assert omni_fleet(leader, "status", "--wait", "-1").returncode == 2
    nowhere = omni_fleet(None, "status", "--once", env={"OMNIFORMATION_CONFIG": ""})
    expected = "omni-fleet: no configuration: give --config FILE, set $OMNIFORMATION_CONFIG, or install"
    assert nowhere.returncode == 2 and nowhere.stderr.startswith(expected) and len(nowhere.stderr.splitlines()) == 1
    missing = omni_fleet(None, "status", "--once", env={"OMNIFORMATION_CONFIG": str(tmp_path / "none.toml")})
    assert missing.returncode == 2 and str(tmp_path / "none.toml") in missing.stderr


def test_a_station_file_and_the_observer_session():
    settings = SessionSettings(listen=("tcp/127.0.0.1:7448",), connect=("tcp/127.0.0.1:7447",))
    observer = settings.observer()
    assert observer.listen == () and observer.connect == ("tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448")


def test_a_station_file_names_the_fleet_and_the_network(tmp_path):
    (tmp_path / "fleet.toml").write_text((EXAMPLES / "fleet.toml").read_text())
    (tmp_path / "station.toml").write_text(
        'fleet = "fleet.toml"\n[comms]\nmode = "client"\nconnect = ["tcp/127.0.0.1:7447"]\n'
    )
    station = fleet.load_station_config(tmp_path / "station.toml")
    assert station.fleet == "lab" and station.comms.mode == "client" and station.comms.listen == ()


def test_what_comes_from_the_network_is_printed_without_control_characters():
    assert fleet.printable("running\x1b[2J\x1b]0;pwned\x07\nrobot 9 ok") == "running?[2J?]0;pwned??robot 9 ok"


@pytest.mark.timeout(120)  # the watcher's output is read until the lines come
def test_a_robot_whose_agent_vanished_is_shown_gone_at_once(tmp_path):
    leader, follower = configs(tmp_path)
    port = free_port()
    follower.write_text(edit(follower.read_text(), "listen = []", f'listen = ["tcp/127.0.0.1:{port}"]'))
    leader.write_text(edit(leader.read_text(), "connect = []", f'connect = ["tcp/127.0.0.1:{port}"]'))  # a mesh
    processes = [
        sim_agent("leader", 0, leader, "--duration", "40"),
        sim_agent("follower", 1, follower, "--duration", "40"),
    ]
    watcher = None
    seen: list[str] = []
    try:
        for process in processes:
            for line in process.stdout:
                if "-> running" in line or "-> waiting_for_leader" in line:
                    break
        # status, once a second, until stopped
        watcher = subprocess.Popen(
            [sys.executable, "-m", "tools.fleet", "--config", str(leader), "status"],
            stdout=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        for line in watcher.stdout:  # the tool hears follower 1 ...
            seen.append(line)
            if line.startswith("robot 1  follower"):
                break
        os.killpg(processes[1].pid, signal.SIGKILL)  # ... and then its agent dies
        processes[1].wait(10)
        for line in watcher.stdout:
            seen.append(line)
            if line.startswith("robot 1  gone"):
                break
    finally:
        for process in [*processes, *([watcher] if watcher else [])]:
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGKILL)
            process.wait(10)
            process.stdout.close()
    assert seen and seen[-1].strip() == "robot 1  gone: its agent's liveliness token vanished", "".join(seen)


# -- a sender id per station ------------------------------------------------------------------
def two_station_fleet(folder, operators: str = "[200, 201]") -> None:
    (folder / "fleet.toml").write_text(
        (EXAMPLES / "fleet.toml").read_text().replace("operators = [200]", f"operators = {operators}", 1)
        + '\n[network.members]\nrobots = ["omni-0", "omni-1", "omni-2"]\nstations = ["base", "laptop"]\n'
    )


def station_file(folder, name: str, tls=None, operator_id: int | None = None):
    lines = ['fleet = "fleet.toml"']
    if operator_id is not None:
        lines.append(f"operator_id = {operator_id}")
    lines += ["[comms]", 'connect = ["tls/127.0.0.1:7447"]' if tls else 'connect = ["tcp/127.0.0.1:7447"]']
    if tls is not None:
        lines += ["[comms.tls]", f'ca = "{tls.ca}"', f'certificate = "{tls.certificate}"', f'key = "{tls.key}"']
    path = folder / f"{name}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_two_stations_with_their_own_certificates_never_share_a_sender_id(tmp_path):
    """Before, every station file without operator_id sent as 200: two stations were one sender
    to the robots (their logs, their command order). Now the certificate names the station."""
    from tls_helpers import make_ca, make_certificate

    from comms.session import TlsSettings

    two_station_fleet(tmp_path)
    ca = make_ca(tmp_path, "fleet-ca")
    ids = {}
    for name in ("laptop", "base"):
        tls = TlsSettings(ca[2], *make_certificate(tmp_path, ca, name))
        ids[name] = fleet.load_station_config(station_file(tmp_path, name, tls)).operator_id
    assert ids == {"base": 200, "laptop": 201}
    tls = TlsSettings(ca[2], *make_certificate(tmp_path, ca, "laptop"))
    with pytest.raises(fleet.ConfigError, match=r"operator_id: 200, but station 'laptop' sends as 201"):
        fleet.load_station_config(station_file(tmp_path, "laptop", tls, operator_id=200))
    stranger = TlsSettings(ca[2], *make_certificate(tmp_path, ca, "visitor"))
    with pytest.raises(fleet.ConfigError, match=r"common name 'visitor' is not among \[network.members\] stations"):
        fleet.load_station_config(station_file(tmp_path, "visitor", stranger))


def test_without_certificates_a_station_of_several_names_its_id(tmp_path, capsys):
    two_station_fleet(tmp_path)
    unnamed = station_file(tmp_path, "station", operator_id=None)
    with pytest.raises(fleet.ConfigError, match=r"operators \[200, 201\]: give this station its own operator_id"):
        fleet.load_station_config(unnamed)
    assert fleet.load_station_config(station_file(tmp_path, "named", operator_id=201)).operator_id == 201
    assert fleet.main(["--config", str(unnamed), "status", "--once", "--wait", "0"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("omni-fleet: ") and "give this station its own operator_id" in line
    # A fleet file with fewer operators than stations, or one id twice, is refused at load.
    for operators, message in (("[200]", "one sender id per station"), ("[200, 200]", "each sender id once")):
        two_station_fleet(tmp_path, operators)
        with pytest.raises(fleet.ConfigError, match=message):
            fleet.load_station_config(station_file(tmp_path, "station", operator_id=200))
