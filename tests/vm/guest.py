"""A QEMU guest booted from Debian's kernel, for the tests that need what this machine's kernel
lacks: SocketCAN (vcan0) and a real systemd.

The guest has no disk. Its initramfs holds a static busybox, ``tests/vm/init`` and the kernel
modules for 9p over virtio and for CAN (resolved with their dependencies from the kernel's
``modules.dep``). Its root is a tmpfs; each host directory it needs is a 9p export of its own,
mounted read-only at the same path as on the host (``/usr``, ``/etc``, the project, its virtual
environment and the Python installation that environment was made from), so the project's
editable install and virtual environment work unchanged. The one writable export is a scratch
directory made for the run: the job script, the guest's exit code, its results. The host's
``/tmp`` is never shared writable (a guest that boots systemd empties its ``/tmp`` at boot).

Needs ``qemu-system-x86``, ``linux-image-amd64`` and ``busybox-static`` (Debian's packages;
``tests/vm/install-packages.sh``). No KVM: a KVM guest hangs at boot on the CI machines
(their CPU shows no VMX or SVM; ``/dev/kvm`` is the ``kvm_pvm`` module's, for PVM guest
kernels, which Debian's is not), so the guest runs under TCG (``-cpu max``: numpy needs AVX2),
15-22 times slower than the host for the CAN rigs on two CPUs, 8.5-12.7 times on one;
``tests/vm/slowness.py`` measures by how much.

By hand, from the project's root (the guest's exit code is this command's)::

    python tests/vm/guest.py -- pytest -n 0 -m vcan -q
"""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
# The host's time for the slowness workload [s], measured before the suite's workers started:
# beside a worker that runs an agent test it took 31-54 ms instead of 17-25 ms, and the guest's
# factor would come out a half to a third of what it is.
HOST_REFERENCE_ENV = "OMNI_HOST_REFERENCE_S"
PROJECT = HERE.parent.parent
BUSYBOX = Path("/bin/busybox")
QEMU = "qemu-system-x86_64"
ACCEL = ["-accel", "tcg,thread=multi", "-cpu", "max"]  # no KVM: see the module docstring
PACKAGES = ("qemu-system-x86", "linux-image-amd64", "busybox-static")
# What the init script loads: 9p over virtio for the exports, CAN with raw and broadcast-manager
# sockets (python-can's send_periodic on SocketCAN uses can-bcm) and the virtual CAN device.
MODULES = ("virtio_pci", "9pnet_virtio", "9p", "can-raw", "can-bcm", "vcan")
GUEST_EXIT_INIT_FAILED = 125


class GuestUnavailable(RuntimeError):
    """What this machine lacks to boot the guest, in one line that says how to get it."""


@dataclass(frozen=True)
class Kernel:
    version: str
    image: Path
    modules: Path


@dataclass
class GuestResult:
    """A finished guest: the job's exit code (None if the guest never wrote one: it crashed or
    timed out), everything it printed on its console, and its scratch directory."""

    exit_code: int | None
    console: str
    scratch: Path
    wall_s: float
    timed_out: bool = False

    def tail(self, lines: int = 60) -> str:
        return "\n".join(self.console.splitlines()[-lines:])


@dataclass
class Guest:
    """One guest run's settings. ``exports`` are host directories shared read-only at their own
    path (the defaults: see :func:`default_exports`); those in ``copies`` are copied into the
    guest's tmpfs instead, writable there and not on the host."""

    memory_mb: int = 3072
    cpus: int = 2
    # QEMU's niceness where this process may raise priority (root): below 0, the guest's CPUs
    # win over the host's other work, so the guest runs as fast as its slowness factor says.
    nice: int = 0
    exports: list[Path] = field(default_factory=lambda: default_exports())
    copies: tuple[Path, ...] = ()  # exports the guest gets as a writable copy on its tmpfs instead
    kernel: Kernel | None = None


def find_kernel() -> Kernel:
    """The newest Debian kernel image in /boot whose modules are installed."""
    found = []
    for image in Path("/boot").glob("vmlinuz-*"):
        version = image.name.removeprefix("vmlinuz-")
        modules = Path("/lib/modules") / version
        if (modules / "modules.dep").exists() and os.access(image, os.R_OK):
            found.append(Kernel(version, image, modules))
    if not found:
        raise GuestUnavailable("no kernel in /boot with its modules; install " + " ".join(PACKAGES))
    return max(
        found, key=lambda kernel: [int(p) if p.isdigit() else 0 for p in kernel.version.replace("-", ".").split(".")]
    )


def check_available() -> Kernel:
    """The kernel to boot, or GuestUnavailable naming what is missing."""
    missing = [
        name for name, ok in (("qemu-system-x86", shutil.which(QEMU)), ("busybox-static", BUSYBOX.exists())) if not ok
    ]
    if missing:
        raise GuestUnavailable(
            f"missing {', '.join(missing)}; install " + " ".join(PACKAGES) + " (tests/vm/install-packages.sh)"
        )
    return find_kernel()


def default_exports() -> list[Path]:
    """The host directories the guest needs, outermost only: /usr (which holds /bin, /lib and
    the kernel modules on Debian), /etc, the project, the running virtual environment and the
    Python it was made from."""
    wanted = [Path("/usr"), Path("/etc"), PROJECT, Path(sys.prefix).resolve(), Path(sys.base_prefix).resolve()]
    outermost: list[Path] = []
    for path in sorted(set(wanted), key=lambda p: len(p.parts)):
        if not any(path.is_relative_to(other) for other in outermost):
            outermost.append(path)
    return outermost


def module_order(kernel: Kernel, wanted=MODULES) -> list[Path]:
    """The module files for ``wanted`` and everything they depend on, dependencies first
    (relative to the kernel's module directory), from ``modules.dep``."""
    depends: dict[str, list[str]] = {}
    by_name: dict[str, str] = {}
    for line in (kernel.modules / "modules.dep").read_text().splitlines():
        path, _, deps = line.partition(":")
        depends[path] = deps.split()
        by_name[Path(path).name.removesuffix(".ko").replace("_", "-")] = path
    order: list[str] = []

    def visit(path: str) -> None:
        for dep in depends[path]:
            visit(dep)
        if path not in order:
            order.append(path)

    for name in wanted:
        key = name.replace("_", "-")
        if key not in by_name:
            raise GuestUnavailable(f"kernel {kernel.version} has no module {name}")
        visit(by_name[key])
    return [Path(path) for path in order]


def build_initramfs(kernel: Kernel, out: Path) -> Path:
    """A gzip'd newc initramfs with busybox, ``tests/vm/init`` and the modules, written to ``out``."""
    with tempfile.TemporaryDirectory(prefix="omni-initramfs-") as tree_dir:
        tree = Path(tree_dir)
        for directory in ("bin", "proc", "sys", "dev", "modules"):
            (tree / directory).mkdir()
        shutil.copy2(BUSYBOX, tree / "bin" / "busybox")
        shutil.copy2(HERE / "init", tree / "init")
        names = []
        for module in module_order(kernel):
            shutil.copy2(kernel.modules / module, tree / "modules" / module.name)
            names.append(module.name)
        (tree / "modules" / "order").write_text("\n".join(names) + "\n")
        files = subprocess.run(["find", "."], cwd=tree, capture_output=True, text=True, check=True).stdout
        archive = subprocess.run(
            ["cpio", "-o", "-H", "newc", "--quiet"], cwd=tree, input=files.encode(), capture_output=True, check=True
        ).stdout
    out.write_bytes(_gzip(archive))
    return out


def _gzip(data: bytes) -> bytes:
    import gzip

    return gzip.compress(data, compresslevel=1)


def run(
    job: str,
    *,
    guest: Guest | None = None,
    timeout: float = 600.0,
    mode: str = "job",
    files: dict[str, str] | None = None,
    scratch: Path | None = None,
    echo: bool = False,
) -> GuestResult:
    """Boot a guest, run the shell script ``job`` in it (as root, cwd the project, the running
    virtual environment first on PATH, vcan0 up), and power it off.

    ``files`` are written into the scratch directory before boot (name → text); the job sees the
    scratch directory as ``/scratch`` and can leave results there. ``mode="systemd"`` boots
    systemd instead of running the job (then ``files`` must hold ``prepare-root.sh``). The guest is
    killed after ``timeout`` seconds. With ``echo`` the console is also copied to stderr as it
    comes (for a run by hand)."""
    guest = guest or Guest()
    kernel = guest.kernel or check_available()
    scratch = scratch or Path(tempfile.mkdtemp(prefix="omni-guest-"))
    initramfs = build_initramfs(kernel, scratch / "initramfs.gz")
    (scratch / "mode").write_text(mode + "\n")
    exports = [path for path in guest.exports if path.exists()]
    copied = set(guest.copies)
    (scratch / "exports").write_text(
        "".join(f"x{i} {path}{' copy' if path in copied else ''}\n" for i, path in enumerate(exports))
    )
    if mode == "job":  # systemd runs no job: nothing to measure the slowness for
        venv_bin = Path(sys.prefix) / "bin"
        (scratch / "job.sh").write_text(
            "set -u\n"
            f"export PATH={shlex.quote(str(venv_bin))}:/usr/local/bin:/usr/bin:/usr/sbin:/bin:/sbin\n"
            "export HOME=/root PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1\n"
            f"cd {shlex.quote(str(PROJECT))}\n"
            # How much slower the guest runs Python than this host, for the tests' time bounds.
            f"export OMNI_SLOWNESS=$(python tests/vm/slowness.py --against {host_reference_seconds():.6f})\n"
            'echo "guest: OMNI_SLOWNESS=$OMNI_SLOWNESS (guest / host time of tests/vm/slowness.py)"\n' + job + "\n"
        )
    for name, text in (files or {}).items():
        (scratch / name).write_text(text)
    command = [
        QEMU,
        "-machine",
        "q35",
        *ACCEL,
        "-smp",
        str(guest.cpus),
        "-m",
        str(guest.memory_mb),
        "-kernel",
        str(kernel.image),
        "-initrd",
        str(initramfs),
        "-append",
        "console=ttyS0 quiet loglevel=3 panic=-1 rdinit=/init",
        "-nographic",
        "-no-reboot",
        "-nic",
        "none",
        "-virtfs",
        f"local,path={scratch},mount_tag=scratch,security_model=none,multidevs=remap",
    ]
    for i, path in enumerate(exports):
        command += ["-virtfs", f"local,path={path},mount_tag=x{i},security_model=none,readonly=on,multidevs=remap"]
    if guest.nice and (guest.nice > 0 or os.geteuid() == 0):
        command = ["nice", "-n", str(guest.nice), *command]
    (scratch / "exit-code").unlink(missing_ok=True)
    start = time.monotonic()
    console: list[str] = []
    timed_out = False
    process = subprocess.Popen(
        command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True
    )
    try:
        _read_console(process, console, start + timeout, echo, scratch / "console.log")
        timed_out = process.poll() is None
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    code_file = scratch / "exit-code"
    text = code_file.read_text().strip() if code_file.exists() else ""
    return GuestResult(
        int(text) if text.isdigit() else None, "".join(console), scratch, time.monotonic() - start, timed_out
    )


def _read_console(process: subprocess.Popen, console: list[str], deadline: float, echo: bool, log: Path) -> None:
    """Collect the console until the guest exits or the deadline passes (a reader thread, so a
    silent guest cannot block past the deadline), also into ``log`` as it comes."""
    import threading

    assert process.stdout is not None
    stdout = process.stdout

    def reader() -> None:
        with log.open("w") as copy:
            for raw in iter(stdout.readline, b""):
                line = raw.decode(errors="replace").replace("\r\n", "\n")
                console.append(line)
                copy.write(line)
                copy.flush()
                if echo:
                    sys.stderr.write(line)

    thread = threading.Thread(target=reader, daemon=True)
    thread.start()
    while process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    thread.join(timeout=2.0)


def host_reference_seconds() -> float:
    """This host's time for the workload of ``tests/vm/slowness.py`` [s] (in a process of its own,
    as the guest measures it): what :func:`remember_host_reference` measured in a quiet moment,
    else measured now."""
    if given := os.environ.get(HOST_REFERENCE_ENV):
        return float(given)
    result = subprocess.run(
        [sys.executable, str(HERE / "slowness.py")], capture_output=True, text=True, check=True, timeout=120
    )
    return float(result.stdout)


def remember_host_reference() -> None:
    """Measure :func:`host_reference_seconds` now, while the machine is quiet, into
    :data:`HOST_REFERENCE_ENV` for this process and those it starts (``tests/conftest.py``
    calls it before the suite's workers start). Nothing where no guest can boot, or where it was
    measured already."""
    if HOST_REFERENCE_ENV in os.environ:
        return
    try:
        check_available()
    except GuestUnavailable:
        return  # the guest tests skip and say why
    os.environ[HOST_REFERENCE_ENV] = f"{host_reference_seconds():.6f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--timeout", type=float, default=900.0, help="kill the guest after this many seconds (default 900)"
    )
    parser.add_argument("--keep", action="store_true", help="keep the scratch directory and print its path")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="the command to run in the guest, after --")
    args = parser.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error("give the command to run in the guest after --, e.g. -- pytest -n 0 -m vcan -q")
    try:
        result = run(shlex.join(command), timeout=args.timeout, echo=True)
    except GuestUnavailable as exc:
        print(f"guest: {exc}", file=sys.stderr)
        return 2
    print(
        f"guest: exit code {result.exit_code}, {result.wall_s:.0f} s" + (" (timed out)" if result.timed_out else ""),
        file=sys.stderr,
    )
    if args.keep:
        print(f"guest: scratch directory {result.scratch}", file=sys.stderr)
    else:
        shutil.rmtree(result.scratch, ignore_errors=True)
    return result.exit_code if result.exit_code is not None else 1


if __name__ == "__main__":
    sys.exit(main())
