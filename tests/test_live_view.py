"""The live view as a Foxglove client sees it: a WebSocket client speaking the Foxglove WebSocket
protocol (``foxglove.websocket.v1``, which foxglove-sdk now names ``foxglove.sdk.v1``; the
protocol's reference client under Node offers either) gets
serverInfo, every robot's channels advertised at once, the path on subscribing, and the robots'
messages: from a live view fed by hand and from ``omni-fleet live`` (omni-sim ``--live``: in the
short paper run of ``tests/test_sim.py``)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from agent_helpers import EXAMPLES
from foxglove_helpers import FoxgloveClient, fleet_topics
from zenoh_helpers import free_port

from comms import topics
from comms.messages import RobotState
from comms.publisher import STATE_QOS, Identity, Publisher
from comms.session import SessionSettings, open_session
from robot_agent.geometry import Path as FleetPath
from tools.foxglove_relay import PROTOCOL, SDK_PROTOCOL, offered, renamed_request, renamed_response
from tools.live_view import LiveView, LiveViewError, RunLogFollower
from tools.mcap_log import path_poses

pytestmark = pytest.mark.timeout(180)


def test_a_client_gets_server_info_every_channel_the_path_and_the_rows():
    path = path_poses(FleetPath.lemniscate())
    view = LiveView((0, 1, 2), path, port=free_port())
    client = FoxgloveClient(view.url)
    try:
        expected = fleet_topics((0, 1, 2))
        client.read_advertisements(expected)
        assert client.server_info["op"] == "serverInfo"
        assert set(client.channels) == expected  # advertised at once, before any message
        assert client.channels["/robot1/estimate"]["schemaName"] == "foxglove.PoseInFrame"
        assert client.channels["/robot1/telemetry"]["schemaName"] == "omniformation.Telemetry"
        assert client.channels["/path"]["encoding"] == "json"
        client.subscribe("/path", "/robot1/estimate", "/robot1/telemetry")
        time.sleep(0.5)  # the server takes the subscriptions in
        row = {"t": 12.5, "estimate": [1.0, 2.0, 0.5], "state": "running", "errors": [0.01, -0.02, 0.0]}
        view.log_row(1, row, t0=10.0, wall0=1_700_000_000.0)
        view.log_row(7, row, t0=10.0, wall0=1_700_000_000.0)  # not in the fleet: dropped, no error
        got = client.messages({"/path", "/robot1/estimate", "/robot1/telemetry"})
        assert len(got["/path"][0][1]["poses"]) == len(path)
        log_time, estimate = got["/robot1/estimate"][0]
        assert log_time == 1_700_000_002_500_000_000 and estimate["frame_id"] == "field"
        assert estimate["pose"]["position"] == {"x": 1.0, "y": 2.0, "z": 0.0}
        assert got["/robot1/telemetry"][0][1] == {"t": 2.5, "state": "running", "errors": [0.01, -0.02, 0.0]}
    finally:
        client.close()
        view.close()


NODE_CLIENT = Path(__file__).parent / "node" / "foxglove_client.mjs"


def node_client(url: str, topics: set[str], protocol: str) -> subprocess.Popen:
    """``@foxglove/ws-protocol``'s FoxgloveClient under Node (tests/node/), offering ``protocol``
    only and subscribing to ``topics``; it prints what it got as one JSON object."""
    if shutil.which("node") is None or not (NODE_CLIENT.parent / "node_modules" / "@foxglove").is_dir():
        pytest.skip("needs node and tests/node/node_modules: run tests/node/install.sh (.ci/run does)")
    return subprocess.Popen(
        ["node", str(NODE_CLIENT), url, ",".join(sorted(topics)), "30", protocol],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip


@pytest.mark.parametrize("protocol", [PROTOCOL, SDK_PROTOCOL])
def test_the_protocols_reference_client_gets_every_channel_and_message_by_either_name(protocol):
    """Lichtblick's client library offers the protocol's name of its specification,
    foxglove.websocket.v1, which foxglove-sdk alone refuses (HTTP 400); the live view takes it,
    and the SDK's own name too."""
    view = LiveView((0, 1, 2), path_poses(FleetPath.lemniscate()), port=free_port())
    wanted = {"/path", "/robot2/estimate", "/robot2/telemetry"}
    client = node_client(view.url, wanted, protocol)
    try:
        row = {"t": 12.5, "estimate": [1.0, 2.0, 0.5], "state": "running", "errors": [0.01, -0.02, 0.0]}
        deadline = time.monotonic() + 40.0
        while client.poll() is None and time.monotonic() < deadline:
            view.log_row(2, row, t0=10.0, wall0=1_700_000_000.0)  # until its subscriptions have had one
            time.sleep(0.1)
        output, errors = client.communicate(timeout=10)
    finally:
        _kill_group(client)
        view.close()
    report = json.loads(output)
    assert client.returncode == 0, (report, errors)
    assert report["protocol"] == protocol
    assert report["serverInfo"]["name"] == "omniformation"
    assert {channel["topic"] for channel in report["channels"]} == fleet_topics((0, 1, 2))
    assert report["messages"]["/robot2/estimate"]["logTime"] == "1700000002500000000"
    assert report["messages"]["/robot2/estimate"]["message"]["pose"]["position"] == {"x": 1.0, "y": 2.0, "z": 0.0}
    assert report["messages"]["/robot2/telemetry"]["message"]["state"] == "running"
    assert len(report["messages"]["/path"]["message"]["poses"]) > 100


def test_the_sdk_alone_refuses_the_protocols_older_name_which_is_why_the_relay_is_there():
    """If foxglove-sdk learns the older name, the relay (tools/foxglove_relay.py) can go."""
    view = LiveView((0,), [], port=free_port())
    client = node_client(f"ws://127.0.0.1:{view._server.port}", {"/robot0/estimate"}, PROTOCOL)
    try:
        output, _ = client.communicate(timeout=40)
    finally:
        _kill_group(client)
        view.close()
    assert client.returncode == 2 and "400" in json.loads(output)["error"], output


def test_the_relay_renames_only_a_request_that_offers_the_older_name_alone():
    head = (
        b"GET / HTTP/1.1\r\nHost: 127.0.0.1:8765\r\nsec-websocket-protocol:  foxglove.websocket.v1 \r\n"
        b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n"
    )
    assert offered(head) == ["foxglove.websocket.v1"]
    renamed = renamed_request(head)
    assert renamed is not None and offered(renamed) == ["foxglove.sdk.v1"]
    assert renamed.endswith(b"\r\n\r\n") and renamed.count(b"\r\n\r\n") == 1
    assert b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n" in renamed and renamed.startswith(b"GET / HTTP/1.1\r\n")
    both = head.replace(b"foxglove.websocket.v1", b"foxglove.websocket.v1, foxglove.sdk.v1")
    assert renamed_request(both) is None  # the SDK picks its own name
    assert renamed_request(head.replace(b"foxglove.websocket.v1", b"chat")) is None
    answer = (
        b"HTTP/1.1 101 Switching Protocols\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\nUpgrade: websocket\r\n\r\n"
    )
    assert renamed_response(answer) == answer.replace(b"foxglove.sdk.v1", b"foxglove.websocket.v1")


def test_a_taken_port_is_one_line():
    view = LiveView((0,), [], port=free_port())
    try:
        with pytest.raises(LiveViewError, match=f"live view on 127.0.0.1:{view.port}"):
            LiveView((0,), [], port=view.port)
    finally:
        view.close()


def test_the_run_log_follower_delivers_complete_rows_only(tmp_path):
    file = tmp_path / "robot1.jsonl"
    got: list[tuple[int, dict]] = []
    follower = RunLogFollower({1: file, 2: tmp_path / "robot2.jsonl"}, lambda robot, row: got.append((robot, row)))
    try:
        with file.open("w") as stream:
            stream.write('{"t": 1.0}\n{"t": 2.0}\n{"t": 3')  # the last one is still being written
            stream.flush()
            time.sleep(0.3)
            assert got == [(1, {"t": 1.0}), (1, {"t": 2.0})]
            stream.write('.0}\nnot json\n{"no": "t"}\n')
    finally:
        follower.close()
    assert got == [(1, {"t": 1.0}), (1, {"t": 2.0}), (1, {"t": 3.0})]


def _kill_group(process: subprocess.Popen) -> None:
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(5)


def test_omni_fleet_live_serves_the_robots_state_messages(tmp_path):
    robot_port = free_port()
    shutil.copy(EXAMPLES / "fleet.toml", tmp_path / "fleet.toml")
    station = tmp_path / "station.toml"
    station.write_text(
        'fleet = "fleet.toml"\n\n[comms]\nmode = "peer"\n'
        f'connect = ["tcp/127.0.0.1:{robot_port}"]\nmulticast_scouting = false\n'
    )
    robot = open_session(SessionSettings(listen=(f"tcp/127.0.0.1:{robot_port}",)))
    port = free_port()
    process = subprocess.Popen(
        [sys.executable, "-m", "tools.fleet", "--config", str(station), "live", "--live-port", str(port),
         "--duration", "60"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )  # fmt: skip
    client = None
    try:
        publisher = Publisher(
            robot, topics.robot_state("lab"), RobotState, Identity.new("lab", 1), time.time, STATE_QOS
        )
        client = FoxgloveClient(f"ws://127.0.0.1:{port}", timeout=30)
        expected = fleet_topics((0, 1), true_pose=False)
        client.read_advertisements(expected)
        assert "/robot1/true" not in client.channels  # only a simulation knows the true pose
        client.subscribe("/robot1/estimate", "/robot1/telemetry")
        deadline = time.monotonic() + 30
        got: dict = {}
        while not {"/robot1/estimate", "/robot1/telemetry"} <= set(got) and time.monotonic() < deadline:
            publisher.put(
                role="follower", pose=(1.5, -0.5, 0.25), reference=(1.4, -0.5, 0.2), errors=(0.1, 0.0, 0.05),
                confidence=0.9, cycle_ms=3.0, solve_ms=0.3, solver_status="ok", fallbacks=0,
                safety_state="running",
            )  # fmt: skip
            got.update(client.messages({"/robot1/estimate", "/robot1/telemetry"}, timeout=0.5))
        assert got["/robot1/estimate"][-1][1]["pose"]["position"] == {"x": 1.5, "y": -0.5, "z": 0.0}
        assert got["/robot1/telemetry"][-1][1]["state"] == "running"
    finally:
        if client is not None:
            client.close()
        _kill_group(process)
        robot.close()


def test_the_shipped_layout_is_the_generated_one_and_names_only_served_topics(capsys):
    from tools import live_view
    from tools.mcap_log import TELEMETRY_KEYS

    assert live_view.main(["layout"]) == 0
    shipped = (EXAMPLES.parent / "docs" / "foxglove-layout.json").read_text()
    assert capsys.readouterr().out == shipped, "python -m tools.live_view layout > docs/foxglove-layout.json"
    document = json.loads(shipped)
    served = fleet_topics((0, 1, 2))
    panels = []

    def walk(content):
        if content["type"] == "panel":
            panels.append(content)
        for item in content.get("items", []):
            walk(item["content"])

    walk(document["content"])
    field, *graphs = panels
    assert set(field["config"]["topics"]) == served - {f"/robot{r}/telemetry" for r in (0, 1, 2)}
    for panel in graphs:
        for series in panel["config"]["paths"]:
            topic, _, rest = series["value"].partition(".")
            assert topic in served and rest.split("[")[0] in TELEMETRY_KEYS, series
