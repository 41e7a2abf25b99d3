"""Preflight checks of a robot's fleet network settings, before its first run (``omni-doctor``).

* :func:`certificate_problems`: the TLS files of ``[comms.tls]``: the key belongs to the
  certificate, the certificate chains to the fleet's CA and has not expired (checked by a TLS
  handshake in memory, client against server, as a Zenoh link would make it), how long until it
  expires, and that no user outside the key's owner and group may read it, nor its group write it.
* :func:`endpoint_problems`: every ``connect`` endpoint accepts a TCP connection, and every
  ``listen`` endpoint can be bound (its address is this machine's, its port is free).

Nothing here opens a Zenoh session; :mod:`comms.clock` measures the clock offset.
"""

from __future__ import annotations

import errno
import os
import socket
import ssl
import stat
import time
from dataclasses import dataclass

from comms.session import SessionSettings, TlsSettings, parse_endpoint

RENEW_WITHIN_DAYS = 30.0  # a certificate that expires sooner is a finding: renew it now


@dataclass(frozen=True)
class CertificateReport:
    """What the TLS check found.

    Attributes:
        subject: the certificate's common name ("" when the handshake failed before it).
        expires: its notAfter, seconds since the epoch (0 when unknown).
        days_left: days from ``now`` to ``expires``.
        problems: each problem in one line; empty when the files are fit for the fleet.
    """

    subject: str
    expires: float
    days_left: float
    problems: tuple[str, ...]


def _handshake(client: ssl.SSLContext, server: ssl.SSLContext) -> dict:
    """A TLS handshake through memory buffers; the certificate the client verified."""
    buffers = [ssl.MemoryBIO() for _ in range(4)]  # client in/out, server in/out
    tls_client = client.wrap_bio(buffers[0], buffers[1], server_side=False)
    tls_server = server.wrap_bio(buffers[2], buffers[3], server_side=True)
    done = {"client": False, "server": False}
    for _ in range(20):
        for name, side in (("client", tls_client), ("server", tls_server)):
            if done[name]:
                continue
            try:
                side.do_handshake()
                done[name] = True
            except ssl.SSLWantReadError:
                pass
        buffers[2].write(buffers[1].read())  # client → server
        buffers[0].write(buffers[3].read())  # server → client
        if all(done.values()):
            return tls_client.getpeercert() or {}
    raise ssl.SSLError("the TLS handshake did not finish")


def _common_name(certificate: dict) -> str:
    for entry in certificate.get("subject", ()):
        for key, value in entry:
            if key == "commonName":
                return str(value)
    return ""


def _linked_certificate(tls: TlsSettings) -> dict:
    """The certificate a peer verifies (``ssl``'s decoded form) after a TLS handshake of these
    files in memory, client against server, as a Zenoh link makes it; ValueError with the reason
    in one line when they make none."""
    server = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    client = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    client.check_hostname = False  # the address is the network's; the chain and the dates are checked here
    try:
        server.load_cert_chain(tls.certificate, tls.key)
        client.load_verify_locations(cafile=str(tls.ca))
    except ssl.SSLError as exc:
        reason = exc.reason or exc
        raise ValueError(f"{tls.certificate} with {tls.key}: {reason} (does the key belong to it?)") from None
    try:
        return _handshake(client, server)
    except ssl.SSLCertVerificationError as exc:
        raise ValueError(f"{tls.certificate} against the CA {tls.ca}: {exc.verify_message}") from None
    except ssl.SSLError as exc:
        raise ValueError(f"{tls.certificate}: {exc.reason or exc}") from None


def certificate_problems(tls: TlsSettings, now: float | None = None) -> CertificateReport:
    """Check the TLS files of a robot or station (see the module docstring)."""
    now = time.time() if now is None else now
    problems: list[str] = []
    mode = stat.S_IMODE(os.stat(tls.key).st_mode)
    if mode & 0o027:  # the service's group may read it (deploy/README.md: group omni, mode 640)
        problems.append(
            f"key {tls.key} is open to other users (mode {mode:04o}): chmod 640 (group omni) or 600 {tls.key}"
        )
    try:
        certificate = _linked_certificate(tls)
    except ValueError as exc:
        return CertificateReport("", 0.0, 0.0, (*problems, str(exc)))
    expires = float(ssl.cert_time_to_seconds(certificate["notAfter"]))
    days_left = (expires - now) / 86400.0
    if days_left < RENEW_WITHIN_DAYS:
        problems.append(
            f"{tls.certificate} expires in {days_left:.0f} days ({certificate['notAfter']}): "
            "renew it (deploy/fleet-certificates.sh)"
        )
    return CertificateReport(_common_name(certificate), expires, days_left, tuple(problems))


def certificate_subject(tls: TlsSettings) -> str:
    """The common name of ``tls``'s certificate, as the fleet's peers see it; ValueError with the
    reason when the files make no link or the certificate has no common name."""
    name = _common_name(_linked_certificate(tls))
    if not name:
        raise ValueError(f"{tls.certificate} has no common name")
    return name


def endpoint_problems(settings: SessionSettings, timeout: float = 1.0) -> list[tuple[str, str | None]]:
    """(endpoint with its role, problem or None) for every listen and connect endpoint."""
    results: list[tuple[str, str | None]] = []
    for endpoint in settings.listen:
        results.append((f"listen {endpoint}", _bind_problem(endpoint)))
    for endpoint in settings.connect:
        results.append((f"connect {endpoint}", _connect_problem(endpoint, timeout)))
    return results


def _bind_problem(endpoint: str) -> str | None:
    protocol, host, port = parse_endpoint(endpoint)
    kind = socket.SOCK_DGRAM if protocol in ("udp", "quic") else socket.SOCK_STREAM
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, kind) as probe:
        try:
            probe.bind((host, port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                return f"port {port} is in use (is omni-agent running?)"
            if exc.errno == errno.EADDRNOTAVAIL:
                return f"{host} is not an address of this machine"
            return f"cannot bind {host}:{port}: {exc.strerror}"
    return None


def _connect_problem(endpoint: str, timeout: float) -> str | None:
    protocol, host, port = parse_endpoint(endpoint)
    if protocol in ("udp", "quic"):
        return None  # connectionless: nothing to try without speaking Zenoh
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return None
    except OSError as exc:
        return f"no answer from {host}:{port}: {exc.strerror or exc} (is the router or that robot's agent up?)"


__all__ = ["CertificateReport", "certificate_problems", "endpoint_problems"]
