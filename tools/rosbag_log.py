"""The run log as a ROS 2 bag (rosbag2, MCAP storage, CDR), for a lab on ROS 2: ``ros2 bag play``,
``ros2 bag info`` and every rosbag2 reader take it.

The same run as ``run.mcap`` (:mod:`tools.mcap_log`), in ROS 2 message types:

=========================  =====================================  ==================================
topic                      type                                   content
=========================  =====================================  ==================================
``/path``                  nav_msgs/msg/Path                      the path, a pose every 5 cm (once)
``/robotN/true``           geometry_msgs/msg/PoseStamped          the simulated true pose
``/robotN/estimate``       geometry_msgs/msg/PoseStamped          the localization estimate
``/robotN/reference``      geometry_msgs/msg/PoseStamped          the reference pose the NMPC tracks
``/robotN/command``        geometry_msgs/msg/Twist                u, v [m/s] (linear x, y), ω [rad/s]
``/robotN/telemetry``      omniformation_msgs/msg/Telemetry       state, errors, timings, wheels
=========================  =====================================  ==================================

Frames and times as in ``run.mcap``: poses in ``field``, stamps and bag times the wall clock of
the start plus the fleet time since. ``Telemetry`` is ours: its definition is
``tools/data/msg/Telemetry.msg`` (in the bag too, so readers need nothing of ours; a ROS 2
workspace builds it as package ``omniformation_msgs``). The CDR, the types of ROS 2 Humble and
the bag's ``metadata.yaml`` are the ``rosbags`` library's (docs/dependencies.md).
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path as FilePath

import numpy as np
from rosbags.interfaces import Connection
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from tools.mcap_log import FRAME, PATH_TOPIC, POSE_KINDS, TELEMETRY_KEYS, finite_pose, ordered_rows
from tools.mcap_log import pose as field_pose

TELEMETRY = "omniformation_msgs/msg/Telemetry"
PATH = "nav_msgs/msg/Path"
POSE = "geometry_msgs/msg/PoseStamped"
TWIST = "geometry_msgs/msg/Twist"
_ARRAYS = ("errors", "command", "reference_velocity", "wheel_setpoints")  # Telemetry's float64[]


def telemetry_definition() -> str:
    """The text of ``Telemetry.msg``."""
    return resources.files("tools").joinpath("data/msg/Telemetry.msg").read_text()


def typestore() -> Typestore:
    """ROS 2 Humble's message types with ours."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(telemetry_definition(), TELEMETRY))
    return store


class _Messages:
    """Builds the bag's messages from run-log values (``store``'s classes)."""

    def __init__(self, store: Typestore) -> None:
        types = store.types
        self._time, self._header = types["builtin_interfaces/msg/Time"], types["std_msgs/msg/Header"]
        self._pose, self._pose_stamped = types["geometry_msgs/msg/Pose"], types[POSE]
        self._point, self._quaternion = types["geometry_msgs/msg/Point"], types["geometry_msgs/msg/Quaternion"]
        self._vector, self._twist = types["geometry_msgs/msg/Vector3"], types[TWIST]
        self._path, self._telemetry = types[PATH], types[TELEMETRY]

    def header(self, nanoseconds: int):
        """A header at ``nanoseconds`` since the epoch (the bag's time of its message, exactly)."""
        sec, nanosec = divmod(nanoseconds, 1_000_000_000)
        return self._header(stamp=self._time(sec=sec, nanosec=nanosec), frame_id=FRAME)

    def pose(self, x: float, y: float, theta: float):
        """The field-plane pose, as run.mcap's (:func:`tools.mcap_log.pose`)."""
        plane = field_pose(float(x), float(y), float(theta))
        return self._pose(
            position=self._point(**plane["position"]), orientation=self._quaternion(**plane["orientation"])
        )

    def pose_stamped(self, nanoseconds: int, values):
        return self._pose_stamped(header=self.header(nanoseconds), pose=self.pose(*values))

    def path(self, nanoseconds: int, samples):
        header = self.header(nanoseconds)
        return self._path(header=header, poses=[self._pose_stamped(header=header, pose=self.pose(*p)) for p in samples])

    def twist(self, command):
        u, v, omega = (float(value) for value in command)
        return self._twist(linear=self._vector(x=u, y=v, z=0.0), angular=self._vector(x=0.0, y=0.0, z=omega))

    def telemetry(self, nanoseconds: int, row: dict, t0: float):
        def number(key: str) -> float:
            value = row.get(key)
            return float(value) if isinstance(value, int | float) else math.nan

        arrays = {
            key: np.array([v if isinstance(v, int | float) else math.nan for v in row.get(key) or []], dtype=np.float64)
            for key in _ARRAYS
        }
        numbers = {key: number(key) for key in TELEMETRY_KEYS if key not in (*_ARRAYS, "t", "state")}
        return self._telemetry(
            header=self.header(nanoseconds),
            t=float(row["t"]) - t0,
            state=str(row.get("state", "")),
            **arrays,
            **numbers,
        )


def write_rosbag(
    folder: FilePath,
    rows_by_robot: dict[int, list[dict]],
    path_samples: list[tuple[float, float, float]],
    t0: float,
    wall0: float,
) -> int:
    """Write the bag ``folder`` (it must not exist; rosbag2 makes it, with ``metadata.yaml``);
    returns the number of messages. ``t0``, ``wall0`` as in :func:`tools.mcap_log.write_run`."""
    store = typestore()
    build = _Messages(store)
    count = 0
    with Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections: dict[str, Connection] = {}

        def put(topic: str, msgtype: str, nanoseconds: int, message) -> None:
            nonlocal count
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(connections[topic], nanoseconds, store.serialize_cdr(message, msgtype))
            count += 1

        if path_samples:
            start = int(round(wall0 * 1e9))
            put(PATH_TOPIC, PATH, start, build.path(start, path_samples))
        for _, robot, row in ordered_rows(rows_by_robot, t0):
            nanoseconds = int(round((wall0 + (row["t"] - t0)) * 1e9))
            for kind in POSE_KINDS:
                if finite_pose(row.get(kind)):
                    put(f"/robot{robot}/{kind}", POSE, nanoseconds, build.pose_stamped(nanoseconds, row[kind]))
            command = row.get("command")
            if isinstance(command, list) and len(command) == 3 and all(isinstance(v, int | float) for v in command):
                put(f"/robot{robot}/command", TWIST, nanoseconds, build.twist(command))
            put(f"/robot{robot}/telemetry", TELEMETRY, nanoseconds, build.telemetry(nanoseconds, row, t0))
    return count
