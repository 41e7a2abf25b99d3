"""The live view's port: a relay that lets a client offering either name of the Foxglove
WebSocket protocol reach foxglove-sdk's server.

foxglove-sdk (0.30) answers only to the WebSocket subprotocol ``foxglove.sdk.v1``; the protocol's
own clients (``@foxglove/ws-protocol``'s ``FoxgloveClient``, Lichtblick, foxglove_bridge's older
users) offer ``foxglove.websocket.v1`` and get HTTP 400. The two are the same protocol under two
names (Foxglove's stance: github.com/orgs/foxglove/discussions/1131), and the SDK has no option
for the older name. So the view keeps the SDK (one well-kept implementation of the protocol) on a
port of its own on loopback, and this relay listens where the user asked:

* it reads a client's HTTP upgrade request (its head, at most :data:`MAX_HEAD_BYTES`); if the
  request offers ``foxglove.websocket.v1`` and not ``foxglove.sdk.v1``, its
  ``Sec-WebSocket-Protocol`` header names the SDK's instead, and the SDK's answer names the one
  the client offered (``Sec-WebSocket-Accept`` depends on the key only, so the handshake holds);
* then it copies bytes both ways, unchanged, until either side closes.

A request that offers the SDK's name, or no protocol at all, goes through unchanged (the SDK
answers it as it would). Plain TCP: the live view does not serve TLS.
"""

from __future__ import annotations

import contextlib
import socket
import threading

SDK_PROTOCOL = "foxglove.sdk.v1"
PROTOCOL = "foxglove.websocket.v1"  # the protocol's name in its specification and its clients
MAX_HEAD_BYTES = 16384  # an upgrade request's head is a few hundred bytes
HEAD_TIMEOUT_S = 10.0  # a client that sends no complete head in this time is dropped


class RelayError(OSError):
    """The relay cannot listen where it was told (a taken port, say)."""


def _lines(head: bytes) -> list[bytes]:
    """An HTTP head's lines, without their CRLF (the blank line at its end left out)."""
    return head.split(b"\r\n\r\n", 1)[0].split(b"\r\n")


def _is_protocol(line: bytes) -> bool:
    return line.split(b":", 1)[0].strip().lower() == b"sec-websocket-protocol"


def _joined(lines: list[bytes]) -> bytes:
    return b"\r\n".join(lines) + b"\r\n\r\n"


def offered(head: bytes) -> list[str]:
    """The subprotocols an HTTP upgrade request's ``head`` offers, in its order."""
    values = [line.split(b":", 1)[1] for line in _lines(head)[1:] if _is_protocol(line) and b":" in line]
    return [name.strip() for value in values for name in value.decode("latin-1").split(",") if name.strip()]


def renamed_request(head: bytes) -> bytes | None:
    """``head`` offering the SDK's name in place of the protocol's older one, or None when it
    need not change (it offers the SDK's name, or not the older one)."""
    names = offered(head)
    if SDK_PROTOCOL in names or PROTOCOL not in names:
        return None
    lines = [line for line in _lines(head) if not _is_protocol(line)]
    return _joined([*lines, f"Sec-WebSocket-Protocol: {SDK_PROTOCOL}".encode()])


def renamed_response(head: bytes) -> bytes:
    """The SDK's answer ``head`` naming the protocol by its older name."""
    protocol = f"Sec-WebSocket-Protocol: {PROTOCOL}".encode()
    return _joined([protocol if _is_protocol(line) else line for line in _lines(head)])


def _read_head(sock: socket.socket) -> tuple[bytes, bytes] | None:
    """(the HTTP head up to and with its blank line, the bytes after it) read from ``sock``, or
    None: it closed first, sent too much, or took too long."""
    data = b""
    while b"\r\n\r\n" not in data:
        if len(data) > MAX_HEAD_BYTES:
            return None
        try:
            chunk = sock.recv(4096)
        except OSError:
            return None
        if not chunk:
            return None
        data += chunk
    end = data.index(b"\r\n\r\n") + 4
    return data[:end], data[end:]


class SubprotocolRelay:
    """Listens on ``host:port`` (0: any free port; :attr:`port` says which) and relays every
    connection to the server on ``127.0.0.1:upstream_port`` (see the module docstring)."""

    def __init__(self, host: str, port: int, upstream_port: int) -> None:
        self._upstream = ("127.0.0.1", upstream_port)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._listener = socket.socket(family, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._listener.bind((host, port))
            self._listener.listen(16)
        except OSError as exc:
            self._listener.close()
            raise RelayError(exc.errno, exc.strerror or str(exc)) from None
        self.port: int = self._listener.getsockname()[1]
        self._lock = threading.Lock()
        self._open: set[socket.socket] = set()
        self._closed = False
        self._thread = threading.Thread(target=self._accept, name="live-view-relay", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop listening and close every relayed connection."""
        with self._lock:
            self._closed = True
            sockets, self._open = list(self._open), set()
        for sock in [self._listener, *sockets]:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
            sock.close()
        self._thread.join(timeout=5.0)

    def _keep(self, sock: socket.socket) -> bool:
        with self._lock:
            if self._closed:
                sock.close()
                return False
            self._open.add(sock)
            return True

    def _drop(self, *sockets: socket.socket) -> None:
        with self._lock:
            for sock in sockets:
                self._open.discard(sock)
        for sock in sockets:
            sock.close()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._listener.accept()
            except OSError:
                return  # closed
            if self._keep(client):
                threading.Thread(target=self._relay, args=(client,), name="live-view-client", daemon=True).start()

    def _relay(self, client: socket.socket) -> None:
        upstream = None
        try:
            client.settimeout(HEAD_TIMEOUT_S)
            request = _read_head(client)
            if request is None:
                return
            head, rest = request
            renamed = renamed_request(head)
            upstream = socket.create_connection(self._upstream, timeout=HEAD_TIMEOUT_S)
            if not self._keep(upstream):
                return
            upstream.sendall((renamed or head) + rest)
            response = _read_head(upstream)
            if response is None:
                return
            answer, rest = response
            client.sendall((renamed_response(answer) if renamed is not None else answer) + rest)
            client.settimeout(None)
            upstream.settimeout(None)
            back = threading.Thread(target=_copy, args=(upstream, client), name="live-view-to-client", daemon=True)
            back.start()
            _copy(client, upstream)
            back.join()
        except OSError:
            pass
        finally:
            self._drop(client, *([upstream] if upstream is not None else []))


def _copy(source: socket.socket, sink: socket.socket) -> None:
    """Bytes from ``source`` to ``sink`` until ``source`` ends; then ``sink``'s sending side is
    shut, so that its peer sees the end too."""
    try:
        while chunk := source.recv(65536):
            sink.sendall(chunk)
    except OSError:
        pass
    finally:
        with contextlib.suppress(OSError):
            sink.shutdown(socket.SHUT_WR)
