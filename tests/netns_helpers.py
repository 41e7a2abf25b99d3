"""A robot LAN made of network namespaces, for the fleet tests that cross a real (virtual) network.

:class:`Lan` creates one namespace per host and one for the switch (a bridge), joins each host to
the bridge with a veth pair, and gives the host its address, the deployment's own
(``192.168.50.0/24``, ``deploy/robots/``). Everything lives in namespaces made for the test and
named with a random suffix, so tests run in parallel, and nothing of it touches the machine's own
interfaces: the root namespace gets no address, no route and no link. ``close()`` (or leaving the
``with``) kills what still runs in the namespaces and deletes them.

Needs root and iproute2 (``ip netns``); CI runs as root.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field

PREFIX_LENGTH = 24


class LanUnavailable(RuntimeError):
    """What this machine lacks for network namespaces, in one line."""


def check_available() -> None:
    if os.geteuid() != 0:
        raise LanUnavailable("network namespaces need root (CI runs as root)")
    if shutil.which("ip") is None:
        raise LanUnavailable("needs iproute2's ip (apt install iproute2)")


def _ip(*args: str, namespace: str | None = None, check: bool = True) -> subprocess.CompletedProcess:
    command = ["ip", *(["-n", namespace] if namespace else []), *args]
    result = subprocess.run(command, capture_output=True, text=True, timeout=20)
    if check and result.returncode != 0:
        raise RuntimeError(f"{' '.join(command)}: {result.stderr.strip()}")
    return result


@dataclass
class Lan:
    """Hosts by name (``{"omni-1": "192.168.50.11", ...}``) on one switch."""

    addresses: dict[str, str]
    tag: str = field(default_factory=lambda: uuid.uuid4().hex[:6])
    _made: list[str] = field(default_factory=list)

    def namespace(self, host: str) -> str:
        return f"omni-{self.tag}-{host}"

    @property
    def switch(self) -> str:
        return f"omni-{self.tag}-switch"

    def _port(self, host: str) -> str:
        """The switch's end of the host's cable (interface names: at most 15 characters)."""
        return f"p{list(self.addresses).index(host)}"

    def open(self) -> Lan:
        check_available()
        try:
            self._add_namespace(self.switch)
            _ip("link", "add", "br0", "type", "bridge", namespace=self.switch)
            _ip("link", "set", "br0", "up", namespace=self.switch)
            for host, address in self.addresses.items():
                space = self.namespace(host)
                self._add_namespace(space)
                _ip("link", "set", "lo", "up", namespace=space)
                # Both ends are made inside the host's namespace, then one is moved to the
                # switch: no interface of this test ever exists in the root namespace.
                _ip("link", "add", "eth0", "type", "veth", "peer", "name", self._port(host), namespace=space)
                _ip("link", "set", self._port(host), "netns", self.switch, namespace=space)
                _ip("addr", "add", f"{address}/{PREFIX_LENGTH}", "dev", "eth0", namespace=space)
                _ip("link", "set", "eth0", "up", namespace=space)
                _ip("link", "set", self._port(host), "master", "br0", namespace=self.switch)
                _ip("link", "set", self._port(host), "up", namespace=self.switch)
        except BaseException:
            self.close()
            raise
        return self

    def _add_namespace(self, name: str) -> None:
        _ip("netns", "add", name)
        self._made.append(name)

    def command(self, host: str, argv: list[str]) -> list[str]:
        """``argv`` run inside ``host``'s namespace."""
        return ["ip", "netns", "exec", self.namespace(host), *argv]

    def cut(self, host: str) -> None:
        """Pull ``host``'s cable out of the switch (its own interface stays up, as when a cable or
        a wireless link is lost)."""
        _ip("link", "set", self._port(host), "down", namespace=self.switch)

    def restore(self, host: str) -> None:
        _ip("link", "set", self._port(host), "up", namespace=self.switch)

    def close(self) -> None:
        for name in reversed(self._made):
            pids = subprocess.run(["ip", "netns", "pids", name], capture_output=True, text=True).stdout.split()
            for pid in pids:
                with contextlib.suppress(ProcessLookupError, ValueError):
                    os.kill(int(pid), signal.SIGKILL)
            _ip("netns", "del", name, check=False)
        self._made.clear()

    def __enter__(self) -> Lan:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()


@contextlib.contextmanager
def lan_or_skip(addresses: dict[str, str]) -> Iterator[Lan]:
    """A pytest fixture's LAN of ``addresses``: the test skips, saying why, where namespaces
    cannot be made (no root, no ``ip``); removed afterwards."""
    import pytest

    try:
        check_available()
    except LanUnavailable as exc:
        pytest.skip(str(exc))
    with Lan(addresses) as made:
        yield made
