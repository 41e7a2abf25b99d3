"""Opening a Zenoh session from the robot's configuration.

``SessionSettings`` say how the robot joins the fleet network: peer or client mode, the
endpoints it listens on and connects to, multicast scouting (off unless the deployment turns it
on: tests and simulations run on loopback only), optional TLS or mutual TLS with certificate
paths, the fleet's access control (keyed on the certificates' common names), a maximum message
size of 64 KiB whatever else is configured, and optionally a Zenoh json5 file (the library's own
format) whose settings are applied first and then overridden by the explicit ones. A session
that cannot open reports the endpoints and the reason in one line (:class:`SessionError`).
"""

from __future__ import annotations

import json
import random
import re
import socket
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

MAX_MESSAGE_BYTES = 64 * 1024  # Zenoh's own limit on a (reassembled) message; its default is 1 GiB
_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic)/(\[[0-9a-fA-F:]+\]|[A-Za-z0-9.-]+):([0-9]{1,5})$")


def parse_endpoint(endpoint: str) -> tuple[str, str, int]:
    """(protocol, host, port) of a Zenoh endpoint such as ``tls/192.168.10.11:7447`` (an IPv6
    host without its brackets); ValueError for anything else."""
    match = _ENDPOINT.fullmatch(endpoint)
    if match is None:
        raise ValueError(f"zenoh endpoint {endpoint!r}: expected PROTOCOL/HOST:PORT, e.g. tcp/127.0.0.1:7447")
    return match[1], match[2].strip("[]"), int(match[3])


class SessionError(RuntimeError):
    """A session that cannot be opened; one line with the endpoints and the reason."""


@dataclass(frozen=True)
class TlsSettings:
    """TLS for the fleet's links; with ``mutual`` both sides present a certificate.

    Attributes:
        ca: the certificate authority that signed every fleet member's certificate (PEM).
        certificate, key: this robot's certificate and private key (PEM).
        mutual: require and verify the peer's certificate too (mTLS).
    """

    ca: Path
    certificate: Path
    key: Path
    mutual: bool = True


@dataclass(frozen=True)
class SessionSettings:
    """How one robot joins the fleet network (see the module docstring)."""

    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    tls: TlsSettings | None = None
    config_file: Path | None = None
    extra: dict = field(default_factory=dict)
    access_control: dict | None = None  # Zenoh's access_control table (comms.access_control)

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "client"):
            raise ValueError(f"zenoh mode must be 'peer' or 'client', got {self.mode!r}")
        for endpoint in (*self.listen, *self.connect):
            parse_endpoint(endpoint)
        if self.mode == "client" and not self.connect:
            raise ValueError("zenoh client mode needs at least one connect endpoint (the router)")
        if self.tls is not None:
            for name in ("ca", "certificate", "key"):
                if not Path(getattr(self.tls, name)).is_file():
                    raise ValueError(f"zenoh TLS {name} file not found: {getattr(self.tls, name)}")

    def observer(self) -> SessionSettings:
        """Settings for a tool run beside this robot's agent (status, commands, clock check):
        it listens on nothing (the agent holds those ports) and connects to every endpoint the
        agent connects to, and to the agent itself."""
        connect = tuple(dict.fromkeys((*self.connect, *self.listen)))
        return SessionSettings(
            mode=self.mode,
            listen=(),
            connect=connect,
            multicast_scouting=self.multicast_scouting,
            tls=self.tls,
            config_file=self.config_file,
            extra=self.extra,
            access_control=self.access_control,
        )


LOWEST_PICKED_PORT = 10000  # below: ports that services are known by
EPHEMERAL_RANGE_FILE = Path("/proc/sys/net/ipv4/ip_local_port_range")


def ephemeral_ports() -> tuple[int, int]:
    """The kernel's range of source ports for outgoing connections (first, last), as this
    network namespace has it; Linux's default where it cannot be read."""
    try:
        low, high = (int(word) for word in EPHEMERAL_RANGE_FILE.read_text().split())
    except (OSError, ValueError):
        return 32768, 60999
    return low, high


def free_loopback_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now (for loopback fleets: tests,
    benchmarks, the simulation), drawn at random outside the kernel's ephemeral range: a port of
    that range (what binding port 0 gives) can be taken by any outgoing connection made before
    the port is listened on, a session's own connections to the others included. Another
    process may still take it before it is used; callers that start several sessions ask for
    one port each."""
    low, high = ephemeral_ports()
    candidates = [
        *range(LOWEST_PICKED_PORT, max(low, LOWEST_PICKED_PORT)),
        *range(max(high + 1, LOWEST_PICKED_PORT), 65536),
    ]
    draw = random.SystemRandom()  # not the seedable module RNG: parallel pickers must not agree
    for _ in range(200 if candidates else 0):
        port = draw.choice(candidates)
        with socket.socket() as probe:
            try:
                probe.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    with socket.socket() as probe:  # every port outside the range taken: one of the range
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def zenoh_config(settings: SessionSettings) -> zenoh.Config:
    """The ``zenoh.Config`` for ``settings``."""
    if settings.config_file is not None:
        try:
            config = zenoh.Config.from_file(str(settings.config_file))
        except Exception as exc:  # zenoh raises its own error type for any bad file
            raise SessionError(f"zenoh config {settings.config_file}: {exc}") from None
    else:
        config = zenoh.Config()
    values = {
        "mode": settings.mode,
        "listen/endpoints": list(settings.listen),
        "connect/endpoints": list(settings.connect),
        "scouting/multicast/enabled": settings.multicast_scouting,
        "scouting/gossip/enabled": settings.multicast_scouting,
    }
    if settings.tls is not None:
        tls = settings.tls
        values.update(
            {
                "transport/link/tls/root_ca_certificate": str(tls.ca),
                "transport/link/tls/listen_certificate": str(tls.certificate),
                "transport/link/tls/listen_private_key": str(tls.key),
                "transport/link/tls/connect_certificate": str(tls.certificate),
                "transport/link/tls/connect_private_key": str(tls.key),
                "transport/link/tls/enable_mtls": tls.mutual,
            }
        )
    if settings.access_control is not None:
        values["access_control"] = settings.access_control
    values.update(settings.extra)
    # Never above 64 KiB, whatever a deployment file or extra says: a peer cannot make a robot
    # buffer a huge message (the messages themselves are at most 8 KiB, comms.messages).
    try:
        configured = int(json.loads(config.get_json("transport/link/rx/max_message_size")))
    except Exception:  # absent or unreadable: the limit below applies
        configured = MAX_MESSAGE_BYTES
    requested = values.get("transport/link/rx/max_message_size", configured)
    requested_bytes = int(requested) if isinstance(requested, int | float | str) else configured
    values["transport/link/rx/max_message_size"] = min(requested_bytes, configured, MAX_MESSAGE_BYTES)
    for key, value in values.items():
        try:
            config.insert_json5(key, json.dumps(value))
        except Exception as exc:
            raise SessionError(f"zenoh config key {key}: {exc}") from None
    return config


def open_session(settings: SessionSettings) -> zenoh.Session:
    """An open Zenoh session, or :class:`SessionError` naming the endpoints and the reason."""
    config = zenoh_config(settings)
    try:
        return zenoh.open(config)
    except Exception as exc:  # zenoh.ZError and friends: report them in one line
        where = ", ".join([*(f"listen {e}" for e in settings.listen), *(f"connect {e}" for e in settings.connect)])
        reason = re.sub(r" at /\S+\.rs:\d+\.?", "", " ".join(str(exc).split()))
        raise SessionError(f"zenoh session ({where or 'no endpoints'}): cannot open: {reason}") from None
