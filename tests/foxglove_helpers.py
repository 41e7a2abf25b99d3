"""A Foxglove WebSocket client for the live view's tests (tools/live_view.py)."""

from __future__ import annotations

import contextlib
import json
import struct
import threading
import time

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from tools.mcap_log import PATH_TOPIC, robot_topics

# foxglove-sdk speaks the Foxglove WebSocket protocol under its new name; the protocol is the one
# of foxglove.websocket.v1 (Foxglove renamed it with the SDK), which the Foxglove app speaks too.
SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # the binary opcode of a message on a subscription


class FoxgloveClient:
    """Just enough of a Foxglove client: connect, read serverInfo and the advertisements,
    subscribe by topic, read messages."""

    def __init__(self, url: str, timeout: float = 20.0) -> None:
        deadline = time.monotonic() + timeout
        self._stack = contextlib.ExitStack()
        while True:
            try:
                self.socket = self._stack.enter_context(connect(url, subprotocols=[SUBPROTOCOL], open_timeout=5))
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        assert self.socket.subprotocol == SUBPROTOCOL
        self.server_info: dict = {}
        self.channels: dict[str, dict] = {}  # topic -> advertised channel
        self._subscriptions: dict[int, str] = {}

    def read_advertisements(self, topics: set[str], timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while not topics <= set(self.channels) and time.monotonic() < deadline:
            self._handle(self.socket.recv(timeout=max(0.1, deadline - time.monotonic())))

    def subscribe(self, *topics: str) -> None:
        subscriptions = []
        for topic in topics:
            subscription = len(self._subscriptions) + 1
            self._subscriptions[subscription] = topic
            subscriptions.append({"id": subscription, "channelId": self.channels[topic]["id"]})
        self.socket.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))

    def messages(self, wanted: set[str], timeout: float = 20.0) -> dict[str, list[tuple[int, dict]]]:
        """Messages by topic, (log time [ns], message), until each topic of ``wanted`` has one."""
        found: dict[str, list[tuple[int, dict]]] = {}
        deadline = time.monotonic() + timeout
        while not wanted <= set(found) and time.monotonic() < deadline:
            try:
                frame = self.socket.recv(timeout=max(0.1, deadline - time.monotonic()))
            except (TimeoutError, ConnectionClosed):  # what came until then
                break
            message = self._handle(frame)
            if message is not None:
                topic, log_time, body = message
                found.setdefault(topic, []).append((log_time, body))
        return found

    def _handle(self, frame):
        if isinstance(frame, str):
            document = json.loads(frame)
            if document["op"] == "serverInfo":
                self.server_info = document
            elif document["op"] == "advertise":
                self.channels.update({channel["topic"]: channel for channel in document["channels"]})
            return None
        assert frame[0] == MESSAGE_DATA, frame[:1]
        subscription, log_time = struct.unpack_from("<IQ", frame, 1)
        return self._subscriptions[subscription], log_time, json.loads(frame[13:])

    def close(self) -> None:
        self._stack.close()


def fleet_topics(robots, true_pose: bool = True) -> set[str]:
    """Every topic of run.mcap for ``robots``: what a live view serves."""
    return {PATH_TOPIC}.union(*(robot_topics(robot, true_pose) for robot in robots))


class BackgroundClient:
    """A client on a thread of its own, for a live view that a blocking call runs (omni-sim in
    the same process): connects as soon as the server is up, subscribes to every topic of
    ``wanted`` and collects messages until it has one of each (or ``timeout``)."""

    def __init__(self, url: str, wanted: set[str], timeout: float = 60.0) -> None:
        self.url, self.wanted, self.timeout = url, wanted, timeout
        self.channels: dict[str, dict] = {}
        self.messages: dict[str, list[tuple[int, dict]]] = {}
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            client = FoxgloveClient(self.url, timeout=self.timeout)
            try:
                client.read_advertisements(self.wanted)
                self.channels = dict(client.channels)
                client.subscribe(*sorted(self.wanted & set(client.channels)))
                self.messages = client.messages(self.wanted, timeout=self.timeout)
            finally:
                client.close()
        except BaseException as exc:  # the test reports it
            self.error = exc

    def join(self) -> None:
        self._thread.join(self.timeout + 10)
