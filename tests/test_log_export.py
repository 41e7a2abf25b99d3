"""omni-log: a run's logs as MCAP or as a ROS 2 bag, read back by a reader we did not write
(rosbags' rosbag2 reader), and the runs a crash left behind."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from test_mcap_log import EXAMPLES, write_log

from tools.log_export import main


def read_bag(folder: Path) -> tuple[dict[str, tuple[str, int]], list[tuple[str, int, object]]]:
    """(topic: (type, count) as the bag's metadata says, every message deserialized in order),
    the bag's own message definitions registered (nothing of ours imported)."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    with Reader(folder) as reader:
        for connection in reader.connections:
            if connection.msgtype not in store.types:
                store.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        topics = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        messages = [(c.topic, t, store.deserialize_cdr(raw, c.msgtype)) for c, t, raw in reader.messages()]
    return topics, messages


def results_folder(tmp_path: Path) -> Path:
    """An omni-sim results folder: logs/ of two robots, config/fleet.toml."""
    run = tmp_path / "runs" / "20261224-101500"
    (run / "logs").mkdir(parents=True)
    (run / "config").mkdir()
    shutil.copy(EXAMPLES / "fleet.toml", run / "config" / "fleet.toml")
    write_log(run / "logs", 0, 50)
    write_log(run / "logs", 1, 40)
    rows = [json.loads(line) for line in (run / "logs" / "robot0.jsonl").read_text().splitlines()]
    for row in rows:
        row["command"] = [0.4, 0.05, 0.1]
        row["wheel_setpoints"] = [1.0, -2.0, None]
        row["supply_v"] = None
    (run / "logs" / "robot0.jsonl").write_text("".join(json.dumps(row) + "\n" for row in rows))
    return run


def test_a_results_folder_becomes_a_ros2_bag_read_back_whole_by_rosbags(tmp_path, capsys):
    run = results_folder(tmp_path)
    assert main([str(run), "--format", "rosbag2"]) == 0
    assert capsys.readouterr().out.strip().endswith("rosbag2: 409 messages from robots 0, 1 (run newest)")
    assert (run / "rosbag2" / "metadata.yaml").is_file()
    topics, messages = read_bag(run / "rosbag2")
    assert topics == {
        "/path": ("nav_msgs/msg/Path", 1),
        "/robot0/true": ("geometry_msgs/msg/PoseStamped", 50),
        "/robot0/estimate": ("geometry_msgs/msg/PoseStamped", 50),
        "/robot0/reference": ("geometry_msgs/msg/PoseStamped", 49),  # no reference before the first solve
        "/robot0/command": ("geometry_msgs/msg/Twist", 50),
        "/robot0/telemetry": ("omniformation_msgs/msg/Telemetry", 50),
        "/robot1/true": ("geometry_msgs/msg/PoseStamped", 40),
        "/robot1/estimate": ("geometry_msgs/msg/PoseStamped", 40),
        "/robot1/reference": ("geometry_msgs/msg/PoseStamped", 39),
        "/robot1/telemetry": ("omniformation_msgs/msg/Telemetry", 40),
    }
    assert len(messages) == sum(count for _, count in topics.values())
    times = [t for _, t, _ in messages]
    assert times == sorted(times)
    by_topic = {topic: [m for name, _, m in messages if name == topic] for topic in topics}
    assert len(by_topic["/path"][0].poses) > 100 and by_topic["/path"][0].header.frame_id == "field"
    pose = by_topic["/robot0/true"][3]
    assert pose.header.frame_id == "field" and math.isclose(pose.pose.position.x, 0.3)
    assert math.isclose(pose.pose.orientation.z, math.sin(0.25))
    twist = by_topic["/robot0/command"][0]
    assert (twist.linear.x, twist.linear.y, twist.angular.z) == (0.4, 0.05, 0.1)
    telemetry = by_topic["/robot0/telemetry"][1]
    assert telemetry.state == "running" and math.isclose(telemetry.t, 0.02)
    assert list(telemetry.errors) == [0.0, 0.01, 0.0] and telemetry.cycle_ms == 4.0
    assert telemetry.wheel_setpoints[:2].tolist() == [1.0, -2.0] and math.isnan(telemetry.wheel_setpoints[2])
    assert math.isnan(telemetry.supply_v) and len(by_topic["/robot1/telemetry"][0].command) == 0
    for _, t, message in messages[1:]:  # each stamp is the bag's time of its message
        if hasattr(message, "header"):
            assert message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec == t

    assert main([str(run), "--format", "rosbag2"]) == 2  # a bag is a new folder
    assert "rosbag2 exists: a bag is a new folder" in capsys.readouterr().err


def test_the_run_a_crash_left_behind_is_listed_and_converted_its_cut_line_left_out(tmp_path, capsys):
    logs = tmp_path / "omniformation"
    logs.mkdir()
    write_log(logs, 1, 30)  # the run after the restart
    crashed = logs / "robot1.20261224T050000Z.jsonl"
    write_log(logs, 1, 20)
    (logs / "robot1.jsonl").replace(crashed)
    with crashed.open("a") as stream:
        stream.write('{"t": 100.5, "state": "runn')  # the crash came while this line was written
    write_log(logs, 1, 30)
    assert main([str(logs), "--list"]) == 0
    assert capsys.readouterr().out.splitlines() == ["newest: robots 1", "20261224T050000Z: robots 1"]
    assert main([str(logs), "--run", "20261224T050000Z"]) == 0
    output = capsys.readouterr()
    assert f"{crashed}: its last line is cut short (the run ended in a crash): left out" in output.err
    assert (
        output.out.strip() == f"{logs / 'run.20261224T050000Z.mcap'}: 79 messages from robots 1 (run 20261224T050000Z)"
    )
    assert main([str(logs), "--run", "20261223T000000Z"]) == 2
    assert capsys.readouterr().err.strip() == (
        f"omni-log: {logs}: no run '20261223T000000Z'; there are: newest, 20261224T050000Z"
    )


@pytest.mark.parametrize(
    "arguments, line",
    [
        (["{tmp}/none"], "omni-log: {tmp}/none: no such folder"),
        (["{tmp}"], "omni-log: {tmp}: no robotN.jsonl run logs"),
        (["{tmp}/bad"], "omni-log: {tmp}/bad/robot0.jsonl:1: not a JSON row"),
        (["{tmp}/rows", "--fleet", "{tmp}/none.toml"], "omni-log: "),
    ],
)
def test_a_bad_folder_or_log_is_one_line(tmp_path, capsys, arguments, line):
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "robot0.jsonl").write_text('nope\n{"t": 1.0}\n')
    (tmp_path / "rows").mkdir()
    write_log(tmp_path / "rows", 0, 3)
    assert main([a.format(tmp=tmp_path) for a in arguments]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith(line.format(tmp=tmp_path)), err
