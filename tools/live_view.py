"""The fleet, live, over the Foxglove WebSocket protocol (foxglove-sdk): ``omni-sim --live`` and
``omni-fleet live``.

The same topics, schemas and frame as ``run.mcap`` (:mod:`tools.mcap_log`): ``/path``, and for
every robot of the fleet ``/robotN/true`` (omni-sim only), ``/robotN/estimate``,
``/robotN/reference`` and ``/robotN/telemetry``. Every channel is made when the view starts, so
a client that connects sees all of them advertised at once, before the first message; the path
is sent again to each client that subscribes to it (it is sent once, not every cycle). Messages
are JSON; their log time is the wall clock. A client may offer either name of the protocol,
``foxglove.sdk.v1`` (the SDK's) or ``foxglove.websocket.v1`` (its specification's, which
``@foxglove/ws-protocol`` and Lichtblick offer): :mod:`tools.foxglove_relay`.

The server listens on 127.0.0.1:8765 unless told otherwise: anyone who reaches the port sees
the fleet, so another address is the user's explicit choice (``--live-host``). Open it in
Foxglove with "Open connection" → Foxglove WebSocket → ``ws://127.0.0.1:8765`` and the layout
``docs/foxglove-layout.json``.

Two feeds: :class:`RunLogFollower` reads the agents' run logs as they grow (omni-sim), and
:func:`state_row` turns the robots' state messages into run-log rows (omni-fleet).
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path as FilePath

import foxglove
import foxglove.layouts
from foxglove.websocket import ServerListener

from tools.foxglove_relay import RelayError, SubprotocolRelay
from tools.mcap_log import PATH_TOPIC, SCHEMAS, path_message, robot_topics, row_messages

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765


class LiveViewError(RuntimeError):
    """A live view that cannot start (its port is taken, say), in one line."""


class LiveView:
    """A Foxglove WebSocket server with the fleet's channels.

    Args:
        robots: the fleet's robot ids (0 is the leader).
        path_samples: (x, y, θ) along the path, for ``/path`` (empty: no path channel).
        host, port: where to listen (port 0: any free port; :attr:`port` says which).
        true_pose: advertise ``/robotN/true`` (a simulation; real robots know only their estimate).
    """

    def __init__(
        self,
        robots: Sequence[int],
        path_samples: list[tuple[float, float, float]],
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        name: str = "omniformation",
        true_pose: bool = True,
    ) -> None:
        self._context = foxglove.Context()
        schemas = {
            schema: foxglove.Schema(name=schema, encoding="jsonschema", data=json.dumps(body).encode())
            for schema, body in SCHEMAS.items()
        }
        topics = {PATH_TOPIC: "foxglove.PosesInFrame"} if path_samples else {}
        for robot in robots:
            topics.update(robot_topics(robot, true_pose))
        self._channels = {
            topic: foxglove.Channel(topic, schema=schemas[schema], message_encoding="json", context=self._context)
            for topic, schema in topics.items()
        }
        self._path = path_samples
        self._lock = threading.Lock()
        try:  # the SDK's server on a loopback port of its own, behind the relay (tools.foxglove_relay)
            self._server = foxglove.start_server(
                name=name, host="127.0.0.1", port=0, context=self._context, server_listener=_ResendPath(self)
            )
        except Exception as exc:  # foxglove-sdk raises its own error type
            raise LiveViewError(f"live view: the Foxglove server did not start: {exc}") from None
        try:
            self._relay = SubprotocolRelay(host, port, self._server.port)
        except RelayError as exc:
            self._server.stop()
            raise LiveViewError(f"live view on {host}:{port}: {exc.strerror}") from None
        self.host, self.port = host, self._relay.port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def send_path(self) -> None:
        """``/path`` now (it is sent to each client that subscribes to it, not every cycle)."""
        now = time.time()
        self._log(PATH_TOPIC, path_message(self._path, now), now)

    def log_row(self, robot: int, row: dict, t0: float, wall0: float) -> None:
        """One run-log row of ``robot`` (``t0``, ``wall0``: the fleet time and the wall clock of
        the same instant, as in :func:`tools.mcap_log.write_run`). Rows of a robot that is not
        in the fleet are dropped."""
        for topic, _schema, seconds, message in row_messages(robot, row, t0, wall0):
            if topic in self._channels:
                self._log(topic, message, seconds)

    def _log(self, topic: str, message: dict, seconds: float) -> None:
        with self._lock:
            self._channels[topic].log(message, log_time=int(seconds * 1e9))

    def close(self) -> None:
        self._relay.close()
        self._server.stop()


class _ResendPath(ServerListener):
    """foxglove-sdk's listener: a client subscribing to ``/path`` gets it at once."""

    def __init__(self, view: LiveView) -> None:
        self._view = view

    def on_subscribe(self, client, channel) -> None:
        if channel.topic == PATH_TOPIC:
            self._view.send_path()


class RunLogFollower:
    """Reads robot run logs (``robotN.jsonl``, one JSON row per line) as the agents write them
    and hands each complete row to ``deliver(robot, row)``, on a thread of its own, every
    ``period`` seconds, until :meth:`close`. A file that does not exist yet is waited for."""

    def __init__(self, files: dict[int, FilePath], deliver: Callable[[int, dict], None], period: float = 0.05) -> None:
        self._files = files
        self._deliver = deliver
        self._period = period
        self._offsets = dict.fromkeys(files, 0)
        self._partial = dict.fromkeys(files, "")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="live view", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self._period):
            self.poll()

    def poll(self) -> None:
        """Deliver every row completed since the last poll."""
        for robot, file in self._files.items():
            try:
                with file.open("r", encoding="utf-8") as stream:
                    stream.seek(self._offsets[robot])
                    text = stream.read()
                    self._offsets[robot] = stream.tell()
            except FileNotFoundError:
                continue
            lines = (self._partial[robot] + text).split("\n")
            self._partial[robot] = lines.pop()  # the last one is not complete yet
            for line in lines:
                try:
                    row = json.loads(line)
                except ValueError:
                    continue  # a line cut by a crash: the run log's own rule
                if isinstance(row, dict) and isinstance(row.get("t"), int | float):
                    self._deliver(robot, row)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.poll()


ROBOT_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f")


def layout(robots: Sequence[int] = (0, 1, 2)) -> foxglove.layouts.Layout:
    """The Foxglove layout of ``docs/foxglove-layout.json``: the field seen from above (the path,
    each robot's true pose as an arrow, its estimate as axes, its reference as a thin arrow, in
    the frame ``field``), the pose errors x_e, y_e, θ_e and the commands u, v, ω of every robot
    over time (the README's Figs. 7 and 8), and each robot's safety state."""
    fl = foxglove.layouts
    topics: dict = {PATH_TOPIC: fl.BaseRendererPosesTopicSettings(visible=True, type="line", line_width=0.02)}
    for robot in robots:
        color = ROBOT_COLORS[robot % len(ROBOT_COLORS)]
        topics[f"/robot{robot}/true"] = fl.BaseRendererPoseTopicSettings(
            visible=True, type="arrow", color=color, arrow_scale=(0.4, 0.08, 0.08)
        )
        topics[f"/robot{robot}/estimate"] = fl.BaseRendererPoseTopicSettings(visible=True, type="axis", axis_scale=0.3)
        topics[f"/robot{robot}/reference"] = fl.BaseRendererPoseTopicSettings(
            visible=True, type="arrow", color=color + "80", arrow_scale=(0.3, 0.03, 0.03)
        )
    field = fl.ThreeDeePanel(
        title="field (frame field)",
        config=fl.ThreeDeeConfig(topics=topics, follow_tf="field", fixed_frame="field"),
    )

    def plot(title: str, key: str, names: tuple[str, str, str]) -> fl.PlotPanel:
        series = [
            fl.PlotSeries(value=f"/robot{robot}/telemetry.{key}[{index}]", label=f"robot {robot} {name}")
            for index, name in enumerate(names)
            for robot in robots
        ]
        return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=series, show_legend=True))

    states = fl.StateTransitionsPanel(
        title="safety state",
        config=fl.StateTransitionsConfig(
            paths=[
                fl.StateTransitionsSeries(value=f"/robot{robot}/telemetry.state", label=f"robot {robot}")
                for robot in robots
            ]
        ),
    )
    battery = fl.PlotPanel(
        title="battery [V]",
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value=f"/robot{robot}/telemetry.supply_v", label=f"robot {robot}") for robot in robots
            ],
            show_legend=True,
        ),
    )
    graphs = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(proportion=2, content=plot("pose errors (Fig. 7)", "errors", ("x_e", "y_e", "θ_e"))),
            fl.SplitItem(proportion=2, content=plot("commands (Fig. 8)", "command", ("u", "v", "ω"))),
            fl.SplitItem(proportion=1, content=states),
            fl.SplitItem(proportion=1, content=battery),
        ],
    )
    content = fl.SplitContainer(
        direction="row", items=[fl.SplitItem(proportion=3, content=field), fl.SplitItem(proportion=2, content=graphs)]
    )
    return fl.Layout(content=content)


def main(argv: list[str] | None = None) -> int:
    """``python -m tools.live_view layout [--robots N]``: print the Foxglove layout (JSON)."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m tools.live_view", description="The Foxglove layout, as JSON.")
    parser.add_argument("what", choices=("layout",))
    parser.add_argument("--robots", type=int, default=3, help="how many robots (default 3, the paper's)")
    args = parser.parse_args(argv)
    if not 1 <= args.robots <= 32:
        parser.error("--robots is from 1 to 32")
    print(json.dumps(json.loads(layout(tuple(range(args.robots))).to_json()), indent=2, ensure_ascii=False))
    return 0


def state_row(state) -> dict:
    """A run-log row from a robot's state message (:class:`comms.messages.RobotState`): its
    estimate, reference and telemetry (no true pose: only a simulation knows it)."""
    return {
        "t": state.stamp,
        "estimate": list(state.pose),
        "reference": list(state.reference),
        "state": state.safety_state,
        "errors": list(state.errors),
        "cycle_ms": state.cycle_ms,
        "solve_ms": state.solve_ms,
        "confidence": state.confidence,
        "supply_v": state.supply_voltage,
    }


if __name__ == "__main__":
    raise SystemExit(main())
