"""omni-doctor, the preflight check: every check passes on a healthy robot (simulated drives on a
CAN bus, a camera that OpenCV opens, mTLS certificates, a time master on loopback), and each one
fails, in its own line, on what it is there to catch. A running agent is never disturbed."""

from __future__ import annotations

import shutil
import socket
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pytest
from can_helpers import NO_VCAN, SLOWNESS, scaled, wait_until
from fake_v4l2 import FakeV4l2Device, install
from tls_helpers import make_ca, make_certificate
from tomli_w import dumps
from zenoh_helpers import free_port

from comms.clock import ClockServer, FleetClock
from comms.preflight import certificate_problems
from comms.publisher import Identity
from comms.session import SessionSettings, TlsSettings, open_session
from drivers.can_bus import open_bus
from drivers.cia402 import NMT_STATE_PRE_OPERATIONAL, State
from drivers.epos import EposBank
from drivers.preflight import interface_status, parse_ip_link
from drivers.sim import MotorSettings, SimulatedDrives
from tools import doctor
from tools.sim import robot_table

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
pytestmark = pytest.mark.timeout(120)


@dataclass
class Robot:
    """One follower robot's world for the doctor: its files, its drives, its fleet's time master."""

    folder: Path
    can: str
    drives: SimulatedDrives
    tls: TlsSettings
    master_port: int
    listen_port: int
    camera: Path
    serials: list[int] = field(default_factory=list)  # as the drives were installed (before a fault)
    closers: list = field(default_factory=list)

    def file(self, **changes) -> Path:
        """The robot file, with top-level tables replaced or keys changed (``drives={...}``)."""
        table = robot_table(1, self.master_port)
        table["comms"] = {
            "mode": "peer",
            "listen": [f"tls/127.0.0.1:{self.listen_port}"],
            "connect": [f"tls/127.0.0.1:{self.master_port}"],
            "multicast_scouting": False,
            "tls": {"ca": str(self.tls.ca), "certificate": str(self.tls.certificate), "key": str(self.tls.key)},
        }
        table["drives"] = {"can": self.can, "node_ids": [1, 2, 3], "serial_numbers": self.serials}
        table["camera"] = {"device": str(self.camera)}
        for name, value in changes.items():
            table[name] = {**table.get(name, {}), **value}
        path = self.folder / "robot.toml"
        path.write_text(dumps(table))
        return path


def run_doctor(capsys, *argv: str) -> tuple[int, dict[str, list[str]]]:
    """omni-doctor's exit code and its lines, by check name (``drive 1`` … as their own)."""
    code = doctor.main(list(argv))
    out = capsys.readouterr().out
    lines: dict[str, list[str]] = {}
    for line in out.splitlines():
        status, _, rest = line.partition(" ")
        if status in (doctor.OK, doctor.FAIL, doctor.SKIP):
            lines.setdefault(rest.strip().split(":")[0], []).append(line)
    return code, lines


HARDWARE_OK = {name: ["ok"] for name in ("configuration", "can", "drive 1", "drive 2", "drive 3", "camera")}


def statuses(lines: dict[str, list[str]]) -> dict[str, list[str]]:
    return {name: [line.split()[0] for line in found] for name, found in lines.items()}


@pytest.fixture
def robot(tmp_path, monkeypatch):
    shutil.copy(EXAMPLES / "fleet.toml", tmp_path / "fleet.toml")
    ca = make_ca(tmp_path, "fleet-ca", days=365)
    tls = TlsSettings(ca[2], *make_certificate(tmp_path, ca, "omni-1", days=365))
    leader_tls = TlsSettings(ca[2], *make_certificate(tmp_path, ca, "omni-0", days=365))
    master_port, listen_port = free_port(), free_port()
    master = open_session(SessionSettings(listen=(f"tls/127.0.0.1:{master_port}",), tls=leader_tls))
    server = ClockServer(master, Identity.new("lab", 0), FleetClock())
    can = f"virtual:doctor-{uuid.uuid4().hex}"
    drive_bus = open_bus(can)
    drives = SimulatedDrives(drive_bus, motor=MotorSettings(2000))
    camera = tmp_path / "video0"  # a V4L2 camera of the nominal model's size (tests/fake_v4l2.py)
    small = FakeV4l2Device(modes=((320, 240, "YUYV", 30.0),))  # one that has no 480×480
    install(monkeypatch, {str(camera): FakeV4l2Device(), str(tmp_path / "small-video"): small})
    world = Robot(tmp_path, can, drives, tls, master_port, listen_port, camera)
    world.serials = [drives.nodes[n].serial_number for n in (1, 2, 3)]
    world.closers = [drives.close, drive_bus.shutdown, server.close, master.close]
    yield world
    for close in world.closers:
        close()


def test_a_healthy_robot_passes_every_check(robot, capsys):
    robot.drives.start()
    code, lines = run_doctor(capsys, "--config", str(robot.file()))
    assert code == 0, lines
    assert statuses(lines) == {**HARDWARE_OK, "certificates": ["ok"], "zenoh": ["ok", "ok"], "clock": ["ok"]}, lines
    assert "heartbeat" in lines["drive 1"][0] and f"serial {robot.drives.nodes[1].serial_number}" in lines["drive 1"][0]
    assert "480×480 px" in lines["camera"][0] and "'omni-1' chains to fleet-ca.pem" in lines["certificates"][0]
    # It left the drives as the agent's start expects them: pre-operational, disabled, still.
    assert all(node.state is State.SWITCH_ON_DISABLED for node in robot.drives.nodes.values())
    assert all(node.nmt_state == NMT_STATE_PRE_OPERATIONAL for node in robot.drives.nodes.values())
    assert np.all(robot.drives.motor_velocities() == 0.0)


def test_a_running_agent_is_never_disturbed(robot, capsys):
    """Hazard: the doctor resets the drives' communication, which would cost a moving robot its
    PDOs. While another master drives the bus it must refuse and touch nothing."""
    robot.drives.start()
    host_bus = open_bus(robot.can)
    bank = EposBank(host_bus, boot_timeout=scaled(2.0), sdo_timeout=scaled(0.5), consumer_timeout_ms=1000)
    bank.start()
    running = threading.Event()
    running.set()

    def loop() -> None:
        while running.is_set():
            bank.read()
            bank.set_wheel_speeds([5.0, 5.0, 5.0])
            time.sleep(0.01)

    driver = threading.Thread(target=loop, daemon=True)
    driver.start()
    try:
        assert wait_until(lambda: np.all(np.abs(robot.drives.motor_velocities()) > 100.0), 2.0)
        code, lines = run_doctor(capsys, "--config", str(robot.file()), "--skip", "clock", "--skip", "zenoh")
        assert code == 1
        assert statuses(lines)["drives"] == ["FAIL"] and "another master" in lines["drives"][0], lines
        assert "drive 1" not in lines
        assert not bank.read().faults and all(
            node.state is State.OPERATION_ENABLED for node in robot.drives.nodes.values()
        )
        assert np.all(np.abs(robot.drives.motor_velocities()) > 100.0)
    finally:
        running.clear()
        driver.join(2.0)
        bank.close()
        host_bus.shutdown()


@pytest.mark.parametrize(
    ("fault", "failing", "says"),
    [
        (lambda d: d.silence(3), ["drive 3"], "did not boot"),
        (lambda d: d.swap_drives(1, 2), ["drive 1", "drive 2"], "serial number"),
        (lambda d: d.set_encoder_resolution(2, 4096), ["drive 2"], "0x3000:05 main sensor resolution is 4096"),
    ],
    ids=["silent", "swapped", "resolution"],
)
def test_each_drive_problem_fails_that_drives_line(robot, capsys, fault, failing, says):
    fault(robot.drives)
    robot.drives.start()
    code, lines = run_doctor(capsys, "--config", str(robot.file()), "--skip", "clock", "--skip", "zenoh")
    assert code == 1
    for wheel in (1, 2, 3):
        name = f"drive {wheel}"
        assert statuses(lines)[name] == (["FAIL"] if name in failing else ["ok"]), lines
    assert all(says in lines[name][0] for name in failing), lines


def test_a_camera_that_does_not_open_or_has_the_wrong_size_fails(robot, capsys):
    robot.drives.start()
    skip = ("--skip", "clock", "--skip", "zenoh", "--skip", "drives", "--skip", "certificates")
    missing = robot.file(camera={"device": str(robot.folder / "video9")})
    code, lines = run_doctor(capsys, "--config", str(missing), *skip)
    assert code == 1 and "cannot open" in lines["camera"][0] and lines["camera"][0].startswith("FAIL")
    small = robot.folder / "small-video"
    code, lines = run_doctor(capsys, "--config", str(robot.file(camera={"device": str(small)})), *skip)
    assert code == 1 and "it gives 320×240 YUYV" in lines["camera"][0] and "480×480" in lines["camera"][0]


def test_recorded_frames_are_checked_as_the_camera_they_stand_for(robot, capsys):
    skip = ("--skip", "clock", "--skip", "zenoh", "--skip", "drives", "--skip", "certificates", "--skip", "can")
    frames = robot.folder / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "0001.png"), np.zeros((480, 480, 3), np.uint8))
    code, lines = run_doctor(
        capsys, "--config", str(robot.file(camera={"source": "file", "device": str(frames)})), *skip
    )
    assert code == 0 and lines["camera"] == [f"ok    camera: recorded frames {frames}: 480×480 px"], lines
    cv2.imwrite(str(frames / "0001.png"), np.zeros((240, 320, 3), np.uint8))
    code, lines = run_doctor(
        capsys, "--config", str(robot.file(camera={"source": "file", "device": str(frames)})), *skip
    )
    assert code == 1 and "320×240 px: the camera model is 480×480 px" in lines["camera"][0], lines


def test_certificates_a_readable_key_a_foreign_ca_and_a_near_expiry_fail(robot, tmp_path):
    assert certificate_problems(robot.tls).problems == ()
    robot.tls.key.chmod(0o644)
    (problem,) = certificate_problems(robot.tls).problems
    assert "mode 0644" in problem and "chmod 640" in problem
    robot.tls.key.chmod(0o640)  # the deployment's: root's, readable by the service's group
    assert certificate_problems(robot.tls).problems == ()
    rogue = make_ca(tmp_path, "rogue-ca", days=365)
    foreign = TlsSettings(robot.tls.ca, *make_certificate(tmp_path, rogue, "intruder", days=365))
    (problem,) = certificate_problems(foreign).problems
    assert "unable to get local issuer certificate" in problem
    soon = TlsSettings(robot.tls.ca, *make_certificate(tmp_path, make_ca(tmp_path, "x", 365), "late", days=10))
    assert certificate_problems(soon).problems  # another CA too: the chain fails first
    fleet_ca = make_ca(tmp_path, "fleet2", days=365)
    expiring = TlsSettings(fleet_ca[2], *make_certificate(tmp_path, fleet_ca, "late", days=10))
    (problem,) = certificate_problems(expiring).problems
    assert "expires in 10 days" in problem and "renew" in problem
    mismatched = TlsSettings(robot.tls.ca, robot.tls.certificate, expiring.key)
    (problem,) = certificate_problems(mismatched).problems
    assert "does the key belong to it?" in problem


def test_a_busy_listen_port_and_an_absent_time_master_fail(robot, capsys):
    robot.drives.start()
    for close in robot.closers[2:]:  # the time master goes away
        close()
    robot.closers = robot.closers[:2]
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", robot.listen_port))
        taken.listen()
        code, lines = run_doctor(capsys, "--config", str(robot.file()), "--skip", "drives", "--skip", "camera")
    assert code == 1
    listen, connect = lines["zenoh"]
    assert listen.startswith("FAIL") and "in use (is omni-agent running?)" in listen
    assert connect.startswith("FAIL") and "no answer from 127.0.0.1" in connect
    assert lines["clock"][0].startswith("FAIL") and "no answer from the time master" in lines["clock"][0]


def test_a_bad_robot_file_is_one_line_and_exit_2(robot, capsys):
    code = doctor.main(["--config", str(robot.file(control={"horizon": -1}))])
    captured = capsys.readouterr()
    assert code == 2 and "Traceback" not in captured.out + captured.err
    assert captured.out.strip().splitlines() == [
        f"FAIL  configuration: {robot.folder / 'robot.toml'}: control.horizon: must be >= 1, got -1"
    ]


def test_a_robot_id_without_a_formation_slot_is_one_line_and_exit_2(robot, capsys):
    code = doctor.main(["--config", str(robot.file(robot={"id": 7}))])
    (line,) = capsys.readouterr().out.strip().splitlines()
    assert code == 2 and line.startswith("FAIL  configuration: ") and "robot.id: 7 is no slot" in line


def test_no_configuration_at_all_is_one_line(capsys, monkeypatch):
    monkeypatch.setenv("OMNIFORMATION_CONFIG", "")
    monkeypatch.setattr(doctor, "default_config", lambda environ, installed: None)
    assert doctor.main([]) == 2
    assert "no configuration" in capsys.readouterr().err


def test_the_sim_flag_checks_simulated_drives_and_camera(capsys):
    code, lines = run_doctor(
        capsys, "--config", str(EXAMPLES / "robot.toml"), "--sim", "--skip", "clock", "--skip", "zenoh"
    )
    assert code == 0, lines
    assert statuses(lines) == {**HARDWARE_OK, "certificates": ["skip"]}


# -- the CAN interface as the kernel reports it --------------------------------------------------
CAN0_UP = (
    '[{"ifindex":3,"ifname":"can0","flags":["NOARP","UP","LOWER_UP","ECHO"],"mtu":16,"operstate":"UP",'
    '"linkinfo":{"info_kind":"can","info_data":{"ctrlmode":[],"state":"ERROR-ACTIVE","restart_ms":100,'
    '"bittiming":{"bitrate":1000000,"sample_point":"0.875","tq":125,"prop_seg":3,"phase_seg1":3,'
    '"phase_seg2":1,"sjw":1}}}}]'
)


def test_ip_link_output_is_read_as_the_kernel_means_it():
    up = parse_ip_link("can0", CAN0_UP)
    assert (up.exists, up.up, up.kind, up.can_state, up.bitrate, up.problem) == (
        True, True, "can", "ERROR-ACTIVE", 1000000, None
    )  # fmt: skip
    assert up.describe() == "can0 up (can) ERROR-ACTIVE 1000000 bit/s"
    bus_off = parse_ip_link("can0", CAN0_UP.replace("ERROR-ACTIVE", "BUS-OFF"))
    assert "BUS-OFF" in (bus_off.problem or "")
    down = parse_ip_link("can0", CAN0_UP.replace('"NOARP","UP","LOWER_UP",', '"NOARP",').replace(':"UP"', ':"DOWN"'))
    assert down.exists and not down.up
    assert "is down" in (down.problem or "")
    assert "no interface can0" in (parse_ip_link("can0", "").problem or "")
    vcan = parse_ip_link("vcan0", '[{"ifname":"vcan0","flags":["NOARP","UP","LOWER_UP"],"operstate":"UNKNOWN",'
                                  '"linkinfo":{"info_kind":"vcan"}}]')  # fmt: skip
    assert (vcan.kind, vcan.bitrate, vcan.problem) == ("vcan", None, None)


def test_a_missing_can_interface_fails_the_can_and_the_drives_lines(robot, capsys):
    code, lines = run_doctor(
        capsys, "--config", str(robot.file(drives={"can": "socketcan:nosuch0"})), "--skip", "clock"
    )
    assert code == 1
    assert lines["can"][0].startswith("FAIL") and "no interface nosuch0" in lines["can"][0], lines
    assert lines["drives"][0].startswith("FAIL"), lines


@pytest.mark.vcan
@NO_VCAN
def test_the_doctor_on_socketcan_vcan0(robot, capsys):
    """The real-socket path: the kernel's view of vcan0 and the drives inspected across it."""
    status = interface_status("socketcan:vcan0")
    assert status is not None and (status.exists, status.up, status.kind, status.problem) == (True, True, "vcan", None)
    drive_bus = open_bus("socketcan:vcan0")
    drives = SimulatedDrives(drive_bus, motor=MotorSettings(2000)).start()
    try:
        serials = [drives.nodes[n].serial_number for n in (1, 2, 3)]
        file = robot.file(
            drives={
                "can": "socketcan:vcan0",
                "serial_numbers": serials,
                "sdo_timeout_ms": min(10000, round(500 * SLOWNESS)),
            }
        )
        code, lines = run_doctor(
            capsys, "--config", str(file), "--skip", "clock", "--skip", "zenoh", "--skip", "camera"
        )
        assert code == 0, lines
        assert lines["can"][0] == "ok    can: socketcan:vcan0 up (vcan)", lines
        assert all(statuses(lines)[f"drive {n}"] == ["ok"] for n in (1, 2, 3)), lines
    finally:
        drives.close()
        drive_bus.shutdown()


def test_a_drive_left_turning_with_no_master_is_stopped_and_named(robot, capsys):
    """Hazard: a drive enabled by a tool that then went away, with no host heartbeat watch
    (0x1016 off), turns at its old target velocity; the doctor must not leave it turning."""
    from can_helpers import ForeignMaster

    from drivers import cia402

    robot.drives.start()
    tool = ForeignMaster(robot.can)
    try:
        node = tool.node(2)
        node.sdo[cia402.MODES_OF_OPERATION].raw = cia402.PROFILE_VELOCITY_MODE
        for controlword in (cia402.CW_SHUTDOWN, cia402.CW_SWITCH_ON, cia402.CW_ENABLE_OPERATION):
            node.sdo[cia402.CONTROLWORD].raw = controlword
        node.sdo[cia402.TARGET_VELOCITY].raw = 600
    finally:
        tool.close()  # the tool is gone; the drive turns on
    assert wait_until(lambda: abs(robot.drives.nodes[2].velocity_rpm) > 500, 2.0)
    code, lines = run_doctor(capsys, "--config", str(robot.file()), "--skip", "clock", "--skip", "zenoh")
    assert code == 1 and lines["drive 2"][0].startswith("FAIL"), lines
    assert "was OPERATION_ENABLED with no master on the bus (quick-stopped and disabled now" in lines["drive 2"][0]
    assert statuses(lines)["drive 1"] == statuses(lines)["drive 3"] == ["ok"]
    assert abs(robot.drives.nodes[2].velocity_rpm) < 5.0
    assert robot.drives.nodes[2].state is State.SWITCH_ON_DISABLED
