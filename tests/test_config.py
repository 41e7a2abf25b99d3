"""Typed configuration loading: every bad value is one line naming the file and the key."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path as FilePath

import pytest

from robot_agent.config.camera_file import camera_file_text
from robot_agent.config.robot import check_condition_12, load_fleet_config, load_robot_config, with_role_weights
from robot_agent.config.toml_reader import MAX_CONFIG_BYTES, ConfigError
from robot_agent.control.settings import TABLE_I

EXAMPLES = FilePath(__file__).resolve().parent.parent / "examples"


@pytest.fixture
def config_dir(tmp_path) -> FilePath:
    for name in ("robot.toml", "fleet.toml"):
        shutil.copy(EXAMPLES / name, tmp_path / name)
    return tmp_path


def test_examples_load():
    robot = load_robot_config(EXAMPLES / "robot.toml")
    assert robot.id == 1 and robot.name == "omni-1"
    assert [m.rolling_deg for m in robot.drive.kinematics.wheel_mounts()] == [30.0, 150.0, -90.0]
    assert robot.drive.gearing.signs == (1, 1, 1)
    assert robot.fleet.name == "lab"
    assert robot.fleet.path.length == pytest.approx(12.061, abs=5e-4)
    assert robot.fleet.formation.followers == [1, 2]
    assert robot.fleet.limits.robot_radius == 0.25
    assert robot.drives.heartbeat_timeout_ms == 250 and robot.drives.node_ids == (1, 2, 3)
    assert robot.drives.sdo_timeout_ms == 500
    assert (robot.sampling.minimum, robot.sampling.maximum) == (0.02, 0.075)


def test_the_camera_model_and_the_field_come_from_their_files(config_dir):
    from localization.camera import CameraModel
    from localization.field import FieldDimensions

    model = CameraModel(center_px=(241.5, 238.0))
    (config_dir / "camera.toml").write_text(camera_file_text(model))
    (config_dir / "field.toml").write_text("[field]\nlength = 12.0\nwidth = 8.0\n")
    replace(config_dir / "robot.toml", "[drives]", '[camera]\ndevice = "/dev/video2"\nmodel = "camera.toml"\n[drives]')
    replace(config_dir / "fleet.toml", "[safety]", '[field]\nfile = "field.toml"\n[safety]')
    robot = load_robot_config(config_dir / "robot.toml")
    assert robot.camera.device == "/dev/video2" and robot.camera.model_file == config_dir / "camera.toml"
    assert robot.camera.camera_model.center_px == (241.5, 238.0)
    assert robot.fleet.field_map.dimensions == FieldDimensions(length=12.0, width=8.0)


def test_a_calibrated_camera_file_gives_the_agent_its_model_and_its_colour_classes(config_dir):
    """omni-calibrate camera writes the colour classes it learned into [colors]; the agent read
    only the mirror model, so a calibrated robot's line extraction ran on the defaults."""
    from localization.camera import CameraModel
    from localization.lines import ColorClasses

    model, colors = CameraModel().with_changes((3.0, -2.0), 1.05), ColorClasses(190, 45, 80, 25)
    (config_dir / "camera.toml").write_text(camera_file_text(model, colors))
    replace(config_dir / "robot.toml", "[drives]", '[camera]\nmodel = "camera.toml"\n[drives]')
    camera = load_robot_config(config_dir / "robot.toml").camera
    assert camera.colors == colors
    assert camera.camera_model.center_px == pytest.approx(model.center_px)
    assert camera.camera_model.ground_distance_m == pytest.approx(model.ground_distance_m)
    (config_dir / "camera.toml").write_text(camera_file_text(model))  # not calibrated on a field: defaults
    assert load_robot_config(config_dir / "robot.toml").camera.colors is None


@pytest.mark.parametrize(
    "old, new, key, message",
    [
        ("[radial]", "[radius]", "radius", "unknown key"),
        ("center_px = [", "centre_px = [", "centre_px", "unknown key"),
        ("green_min = 80", "green_min = 300", "colors.green_min", "must be <= 255, got 300"),
        ("[mask]", "[mask]\ninner = 3", "mask.inner", "unknown key"),
        ("[radial]\npixel_radius = [", "[radial]\npixel_radius = [500.0, ", "", "two arrays of equal length"),
    ],
)
def test_a_bad_camera_file_names_its_own_file_and_key(config_dir, old, new, key, message):
    from localization.camera import CameraModel
    from localization.lines import ColorClasses

    text = camera_file_text(CameraModel(), ColorClasses(190, 45, 80, 25))
    assert old in text, text
    (config_dir / "camera.toml").write_text(text.replace(old, new.replace("[500.0, ", "[\n    500.0,"), 1))
    replace(config_dir / "robot.toml", "[drives]", '[camera]\nmodel = "camera.toml"\n[drives]')
    with pytest.raises(ConfigError) as info:
        load_robot_config(config_dir / "robot.toml")
    line = str(info.value)
    assert info.value.key == "camera.model" and "\n" not in line, line
    assert f"{config_dir / 'camera.toml'}: {key + ': ' if key else ''}" in line and message in line, line


def test_without_camera_and_field_tables_the_nominal_ones_are_used():
    from localization.camera import CameraModel

    robot = load_robot_config(EXAMPLES / "robot.toml")
    assert robot.camera.device == "/dev/video0" and robot.camera.model_file is None
    assert robot.camera.camera_model == CameraModel()
    assert robot.fleet.field is None and robot.fleet.field_map.dimensions.length == 18.0


def replace(file: FilePath, old: str, new: str) -> None:
    text = file.read_text()
    assert old in text, old
    file.write_text(text.replace(old, new, 1))


@pytest.mark.parametrize(
    "file, old, new, key, message",
    [
        ("robot.toml", "id = 1\n", "", "robot.id", "missing"),
        ("robot.toml", "id = 1", 'id = "one"', "robot.id", "expected an integer"),
        ("robot.toml", "wheel_radius_m = 0.04", "wheel_radius_m = -0.04", "kinematics.wheel_radius_m", "must be > 0"),
        ("robot.toml", "wheel_radius_m = 0.04", "wheel_radius_m = nan", "kinematics.wheel_radius_m", "finite"),
        (
            "robot.toml",
            "wheel_angle_deg = 30.0",
            "wheel_angle_deg = 90.0",
            "kinematics.wheel_angle_deg",
            "cannot produce every body motion",
        ),
        (
            "robot.toml",
            "wheel_signs = [1, 1, 1]",
            "wheel_signs = [1, 2, 1]",
            "kinematics.wheel_signs[1]",
            "one of -1, 1",
        ),
        ("robot.toml", "gear_ratio = 12.0", "gear_ratoi = 12.0", "kinematics.gear_ratoi", "unknown key"),
        ("robot.toml", "gear_ratio = 12.0", "", "kinematics.gear_ratio", "missing"),
        ("robot.toml", "[robot]", "[robot]\ncolour = 'red'", "robot.colour", "unknown key"),
        (
            "robot.toml",
            "heartbeat_timeout_ms = 250",
            "heartbeat_timeout_ms = 20",
            "drives.heartbeat_timeout_ms",
            "must be >= 100",
        ),
        (
            "robot.toml",
            "heartbeat_timeout_ms = 250",
            "heartbeat_timeout_ms = 250\nsdo_timeout_ms = 20000",
            "drives.sdo_timeout_ms",
            "must be <= 10000",
        ),
        (
            "robot.toml",
            "[drives]",
            '[camera]\nmodel = "camera.toml"\n[drives]',
            "camera.model",
            "camera.toml: file not found",
        ),
        (
            "robot.toml",
            "[drives]",
            '[camera]\nmodel = "robot.toml"\n[drives]',
            "camera.model",
            "robot.toml: fleet: unknown key",
        ),
        ("robot.toml", "[drives]", '[camera]\ndevice = ""\n[drives]', "camera.device", "must not be empty"),
        (
            "fleet.toml",
            "[safety]",
            '[field]\nfile = "field.toml"\n[safety]',
            "field.file",
            "field.toml: file not found",
        ),
        (
            "fleet.toml",
            "[safety]",
            '[field]\nfile = "fleet.toml"\n[safety]',
            "field.file",
            "fleet.toml: name: unknown key",
        ),
        ("robot.toml", "min_period_s = 0.02", "min_period_s = 0.001", "control.min_period_s", "must be >= 0.005"),
        ("robot.toml", "max_period_s = 0.075", "max_period_s = 0.01", "control.max_period_s", "must be >= 0.02"),
        ("fleet.toml", 'name = "lab"', 'name = "my lab!"', "name", "letters, digits"),
        ("fleet.toml", 'builtin = "paper"', 'builtin = "diamond"', "formation.builtin", "unknown value"),
        ("fleet.toml", 'builtin = "lemniscate"', 'builtin = "spiral"', "path.builtin", "unknown value"),
        ("fleet.toml", 'builtin = "lemniscate"', 'builtin = "lemniscate"\na = 2.0', "path", "or a curve"),
        ("fleet.toml", 'builtin = "lemniscate"', 'curve = "circle"', "path.radius", "missing"),
        ("fleet.toml", 'builtin = "lemniscate"', 'curve = "circle"\nradius = 2\nb = 1', "path.b", "not a key of curve"),
        ("fleet.toml", 'builtin = "paper"', 'builtin = "paper"\nfile = "x.toml"', "formation", "either file, builtin"),
        ("fleet.toml", "robot_radius_m = 0.25", "robot_radius_m = -0.25", "safety.robot_radius_m", "must be > 0"),
        ("fleet.toml", "state_rate_hz = 10", "state_rate_hz = 0.5", "network.state_rate_hz", "must be >= 1"),
        # A station's sender id that is a robot's: that robot's messages and the station's stop and
        # resume could not be told apart (and, without TLS, the robot could resume the fleet).
        ("fleet.toml", "operators = [200]", "operators = [2]", "network.operators", "2 is robot 2's id in formation"),
        (
            "fleet.toml",
            "robot_radius_m = 0.25",
            "robot_radius_m = 0.45",
            "formation",
            "the leader and follower 1 come 0.63 m apart",
        ),
    ],
)
def test_bad_values_name_file_and_key(config_dir, file, old, new, key, message):
    replace(config_dir / file, old, new)
    with pytest.raises(ConfigError) as info:
        load_robot_config(config_dir / "robot.toml")
    text = str(info.value)
    assert info.value.file == str(config_dir / file), text
    assert info.value.key == key, text
    assert message in text
    assert "\n" not in text


def test_a_follower_timeout_shorter_than_three_state_periods_is_refused(config_dir):
    """At state_rate_hz = 2 a follower's states come every 0.5 s: the leader's default timeout
    (0.5 s) would call a running follower silent between two of them."""
    replace(config_dir / "fleet.toml", "state_rate_hz = 10", "state_rate_hz = 2")
    with pytest.raises(ConfigError) as info:
        load_robot_config(config_dir / "robot.toml")
    assert info.value.file == str(config_dir / "robot.toml") and info.value.key == "supervisor.follower_timeout_s"
    text = str(info.value)
    assert "0.5 s is shorter than three state periods" in text and "state_rate_hz = 2 (1.5 s" in text
    replace(config_dir / "robot.toml", "[drives]", "[supervisor]\nfollower_timeout_s = 1.5\n[drives]")
    assert load_robot_config(config_dir / "robot.toml").fleet.network.state_rate == 2.0


def test_overlapping_transitions_in_a_fleet_formation_file(config_dir):
    (config_dir / "formation.toml").write_text(
        'name = "overlap"\n'
        "[shapes.a]\n1 = [-0.7, 0.5]\n[shapes.b]\n1 = [-0.7, 0.0]\n"
        '[[schedule]]\nshape = "a"\n'
        '[[schedule]]\nshape = "b"\nwindow = [2.0, 4.0]\n'
        '[[schedule]]\nshape = "a"\nwindow = [3.0, 5.0]\n'
    )
    replace(config_dir / "fleet.toml", 'builtin = "paper"', 'file = "formation.toml"')
    with pytest.raises(ConfigError) as info:
        load_fleet_config(config_dir / "fleet.toml")
    assert info.value.file == str(config_dir / "formation.toml")
    assert "overlap" not in (info.value.key or "") and "inside the previous transition" in str(info.value)


def test_missing_and_malformed_files(config_dir):
    replace(config_dir / "robot.toml", 'fleet = "fleet.toml"', 'fleet = "nowhere.toml"')
    with pytest.raises(ConfigError, match=r"nowhere\.toml: file not found"):
        load_robot_config(config_dir / "robot.toml")
    (config_dir / "fleet.toml").write_text("name = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_fleet_config(config_dir / "fleet.toml")
    with pytest.raises(ConfigError, match="is a directory"):
        load_fleet_config(config_dir)


def test_control_settings_come_from_the_robot_file_with_table_i_defaults(config_dir):
    robot = load_robot_config(EXAMPLES / "robot.toml")
    control = robot.control
    assert control.weights.q == (1.0, 1.0, 1.0) and control.weights.r == (0.2, 0.2, 0.2)  # follower1
    assert control.horizon == 20 and control.terminal.vector == (2.0, 2.0, 2.0)
    assert control.limits.max_wheel_speed == robot.drive.max_wheel_speed
    assert control.desired_speed == robot.fleet.speed == 0.4
    # Without a [control] table: the column of the robot's role and slot (it was the leader's
    # for every robot, so a follower's file without table_i ran with the leader's R).
    text = (config_dir / "robot.toml").read_text()
    (config_dir / "robot.toml").write_text(text.split("[control]")[0])
    unset = load_robot_config(config_dir / "robot.toml")
    assert not unset.weights_given
    for slot, column in ((0, "leader"), (1, "follower1"), (2, "follower2"), (3, "follower1"), (4, "follower2")):
        assert with_role_weights(unset, slot).control.weights == TABLE_I[column], slot
    assert with_role_weights(robot, 0).control.weights == TABLE_I["follower1"]  # named in the file: kept
    replace(config_dir / "robot.toml", "[kinematics]", '[control]\ntable_i = "follower2"\nhorizon = 3\n\n[kinematics]')
    control = load_robot_config(config_dir / "robot.toml").control
    assert control.weights.q == (0.5, 0.5, 0.5) and control.horizon == 3


@pytest.mark.parametrize(
    "old, new, key, message",
    [
        ('table_i = "follower1"', 'table_i = "follower3"', "control.table_i", "unknown value"),
        ("horizon = 20", "horizon = 0", "control.horizon", "must be >= 1"),
        ("alpha = 2.0", "alpha = -2.0", "control.alpha", "must be >= 0"),
        ("max_path_rate_m_s = 0.8", "max_path_rate_m_s = 0.3", "control.max_path_rate_m_s", "speed_m_s"),
        ("horizon = 20", "horizon = 20\nq = [1, 0, 1]", "control.q[1]", "must be > 0, got 0"),
        ("horizon = 20", "horizn = 20", "control.horizn", "unknown key"),
    ],
)
def test_bad_control_values(config_dir, old, new, key, message):
    replace(config_dir / "robot.toml", old, new)
    with pytest.raises(ConfigError) as info:
        load_robot_config(config_dir / "robot.toml")
    assert info.value.key == key, str(info.value)
    assert message in str(info.value)


def test_comms_settings_come_from_the_robot_file(config_dir):
    comms = load_robot_config(EXAMPLES / "robot.toml").comms
    assert comms.mode == "peer" and not comms.multicast_scouting
    assert comms.listen == ("tcp/127.0.0.1:7448",) and comms.connect == ("tcp/127.0.0.1:7447",)
    for name in ("ca.pem", "me.pem", "me.key"):
        (config_dir / name).write_text("-----BEGIN-----\n")
    replace(
        config_dir / "robot.toml",
        "# [comms.tls]",
        '[comms.tls]\nca = "ca.pem"\ncertificate = "me.pem"\nkey = "me.key"\n#',
    )
    tls = load_robot_config(config_dir / "robot.toml").comms.tls
    assert tls.ca == config_dir / "ca.pem" and tls.mutual


@pytest.mark.parametrize(
    "old, new, key, message",
    [
        ('mode = "peer"', 'mode = "router"', "comms.mode", "unknown value"),
        ('listen = ["tcp/127.0.0.1:7448"]', 'listen = ["127.0.0.1"]', "comms", "expected PROTOCOL/HOST:PORT"),
        ('listen = ["tcp/127.0.0.1:7448"]', "listen = [7448]", "comms.listen[0]", "expected a string, got an integer"),
        ('mode = "peer"', 'mode = "peer"\nzenoh_config = "none.json5"', "comms.zenoh_config", "file not found"),
    ],
)
def test_bad_comms_values(config_dir, old, new, key, message):
    replace(config_dir / "robot.toml", old, new)
    with pytest.raises(ConfigError) as info:
        load_robot_config(config_dir / "robot.toml")
    assert info.value.key == key, str(info.value)
    assert message in str(info.value)


# -- condition (12) at load, in discrete time -----------------------------------


@pytest.mark.parametrize("slot, role", [(0, "leader"), (1, "follower"), (2, "follower")])
def test_table_i_meets_condition_12_at_every_period_the_defaults_allow(config_dir, slot, role):
    replace(config_dir / "robot.toml", 'table_i = "follower1"', "")
    config = with_role_weights(load_robot_config(config_dir / "robot.toml"), slot)
    check_condition_12(config, role)


def test_follower_1_at_the_former_upper_bound_of_delta_is_refused_with_its_margin(config_dir):
    """Table I's follower 1 with δ up to 0.1 s (the default before): (12) fails in discrete time."""
    replace(config_dir / "robot.toml", "max_period_s = 0.075", "max_period_s = 0.1")
    config = load_robot_config(config_dir / "robot.toml")
    with pytest.raises(ConfigError) as caught:
        check_condition_12(config, "follower")
    message = str(caught.value)
    assert message.startswith(f"{config_dir / 'robot.toml'}: control: condition (12) fails at δ = 0.084 s")
    assert "Q [1.0, 1.0, 1.0], R [0.2, 0.2, 0.2]" in message and "lower max_period_s" in message
    assert "\n" not in message


def test_the_agent_refuses_weights_that_break_condition_12_in_one_line(config_dir):
    replace(config_dir / "robot.toml", 'table_i = "follower1"', "q = [1.0, 1.0, 1.0]\nr = [1.0, 1.0, 1.0]")
    command = ["--role", "follower", "--robot", "1", "--config", str(config_dir / "robot.toml"), "--check"]
    result = subprocess.run(
        [sys.executable, "-m", "robot_agent.cli", *command], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 2, result.stdout + result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert "control: condition (12) fails at δ = 0.02 s for Q [1.0, 1.0, 1.0], R [1.0, 1.0, 1.0]" in line
    assert "V(x+) - V(x) + δ F = +" in line


def check_in_a_process(robot_file: FilePath) -> subprocess.CompletedProcess:
    """``omni-agent --check`` on ``robot_file`` in its own process group, killed after 60 s."""
    command = [sys.executable, "-m", "robot_agent.cli", "--role", "follower", "--robot", "1"]
    process = subprocess.Popen(
        [*command, "--config", str(robot_file), "--check"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        stdout, stderr = process.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        stdout, stderr = process.communicate()
        pytest.fail(f"--check hung on {robot_file}: {stderr[-500:]}")
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)


@pytest.mark.parametrize("kind", ["device", "fifo"])
@pytest.mark.parametrize(
    "file, old, new",
    [
        ("robot.toml", 'fleet = "fleet.toml"', 'fleet = "{special}"'),
        ("robot.toml", "[drives]", '[camera]\nmodel = "{special}"\n[drives]'),
        ("fleet.toml", "[safety]", '[field]\nfile = "{special}"\n[safety]'),
        ("fleet.toml", 'builtin = "lemniscate"', 'file = "{special}"'),
        ("fleet.toml", 'builtin = "paper"', 'file = "{special}"'),
    ],
)
def test_a_configuration_naming_a_device_or_a_fifo_is_refused_in_one_line(config_dir, kind, file, old, new):
    special = config_dir / "special.toml"
    if kind == "fifo":
        os.mkfifo(special)
    else:
        special.symlink_to("/dev/zero")
    replace(config_dir / file, old, new.format(special=special))
    result = check_in_a_process(config_dir / "robot.toml")
    assert result.returncode == 2, result.stdout + result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert f"{special}: not a regular file" in line


def test_a_robot_file_naming_dev_zero_as_its_fleet_file_is_refused_in_one_line(config_dir):
    replace(config_dir / "robot.toml", 'fleet = "fleet.toml"', 'fleet = "/dev/zero"')
    with pytest.raises(ConfigError, match=r"^/dev/zero: not a regular file"):
        load_robot_config(config_dir / "robot.toml")


def test_a_configuration_file_over_the_size_cap_is_refused_in_one_line(config_dir):
    (config_dir / "fleet.toml").write_text((config_dir / "fleet.toml").read_text() + "#" * (MAX_CONFIG_BYTES + 1))
    with pytest.raises(ConfigError, match=r"fleet\.toml: larger than 1 MiB"):
        load_robot_config(config_dir / "robot.toml")


@pytest.mark.parametrize(
    "node_ids, message",
    [
        # 0x764: its own heartbeat would feed the other drives' watch of the host
        ("[1, 100, 3]", "node id 100 is the host's: its heartbeat 0x764 is the one the drives watch"),
        ("[100, 2, 3]", "node id 100 is the host's"),
    ],
)
def test_a_drive_on_an_identifier_the_bus_already_uses_is_refused_at_load(config_dir, node_ids, message):
    replace(config_dir / "robot.toml", "node_ids = [1, 2, 3]", f"node_ids = {node_ids}")
    with pytest.raises(ConfigError) as info:
        load_robot_config(config_dir / "robot.toml")
    assert info.value.key == "drives.node_ids" and message in str(info.value), str(info.value)
    result = check_in_a_process(config_dir / "robot.toml")
    assert result.returncode == 2, result.stdout + result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert message in line


def test_the_longest_gap_between_cycles_is_twice_the_longest_period(config_dir):
    robot = load_robot_config(config_dir / "robot.toml")
    assert robot.sampling.maximum == 0.075 and robot.supervisor.max_cycle_gap_s == pytest.approx(0.15)


def test_the_clock_drift_bound_reaches_the_synchronizer(config_dir):
    from comms.clock import ClockSynchronizer, FleetClock
    from comms.publisher import Identity

    replace(config_dir / "fleet.toml", "clock_max_drift_ppm = 500", "clock_max_drift_ppm = 200")
    network = load_robot_config(config_dir / "robot.toml").fleet.network
    assert network.clock_limits.max_drift == pytest.approx(200e-6)
    sync = ClockSynchronizer(None, Identity.new("lab", 1), FleetClock(), limits=network.clock_limits)
    assert sync.max_drift == pytest.approx(200e-6) and sync.max_jump == pytest.approx(0.05)
