"""Loading a drive's object dictionary (maxon's DCF) for one node id, parsed once per file.

canopen's ``import_od`` parses the DCF with ``configparser``: about 40 ms for maxon's EPOS4 file
on a desktop core (3,300 variables), and every node needs its own copy (its COB-IDs depend on the
node id, and a local node writes values into it). A bank of three drives and their simulation
parsed it six times per start, 0.45 s of a test rig's set-up and several seconds under emulation.
:func:`load_dictionary` parses each (file, node id) once and hands out independent copies
(unpickled from the first parse: about 2 ms).

Across processes the parse is kept on disk as well, in ``$OMNIFORMATION_CACHE/dictionaries``
(beside the compiled NMPC code in ``casadi``; ``/var/cache/omniformation`` under systemd, else
``~/.cache/omniformation``), so an agent that systemd restarts does not parse its
drives' files again (three parses were 0.28 s of a start here, 6 s in the QEMU guest). Both
memos cache a pure function of the file's bytes, the node id and the canopen and Python
versions, keyed by those: an edited DCF is parsed again, and nothing a caller gets depends on
whether a memo was there. A cache entry that cannot be read or written is parsed again. The
cache directory is trusted as the compiled code beside it is (the agent's own, mode 0700).
"""

from __future__ import annotations

import functools
import hashlib
import os
import pickle
import sys
import tempfile
from pathlib import Path

import canopen


def load_dictionary(dcf: str | Path, node_id: int) -> canopen.ObjectDictionary:
    """A fresh object dictionary of ``dcf`` for ``node_id`` ($NODEID resolved), the caller's to
    change. Raises what ``canopen.import_od`` raises for a missing or malformed file."""
    path = Path(dcf).resolve()
    stat = path.stat()
    return pickle.loads(_parsed(str(path), stat.st_mtime_ns, stat.st_size, node_id))


def cache_folder() -> Path:
    """Where parsed dictionaries are kept between processes: ``dictionaries`` in the cache root
    (``$OMNIFORMATION_CACHE``, else ``~/.cache/omniformation``), beside the compiled NMPC code."""
    root = os.environ.get("OMNIFORMATION_CACHE")
    return (Path(root) if root else Path.home() / ".cache" / "omniformation") / "dictionaries"


@functools.lru_cache(maxsize=32)
def _parsed(path: str, mtime_ns: int, size: int, node_id: int) -> bytes:
    data = Path(path).read_bytes()
    versions = f"{node_id}|{canopen.__version__}|{sys.version_info[:2]}|{pickle.HIGHEST_PROTOCOL}"
    file = cache_folder() / f"{hashlib.sha256(data + versions.encode()).hexdigest()[:40]}.pickle"
    try:
        blob = file.read_bytes()
        pickle.loads(blob)  # a truncated or foreign entry is parsed again
        return blob
    except Exception:  # absent, unreadable or not a pickle: parse
        pass
    blob = pickle.dumps(canopen.import_od(path, node_id=node_id))
    _store(file, blob)
    return blob


def _store(file: Path, blob: bytes) -> None:
    """Write ``blob`` to ``file`` atomically (a reader never sees half of it); failures are ignored."""
    try:
        file.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        handle, temporary = tempfile.mkstemp(dir=file.parent, prefix=".part-")
    except OSError:
        return
    try:
        with os.fdopen(handle, "wb") as stream:
            stream.write(blob)
        os.replace(temporary, file)
    except OSError:
        Path(temporary).unlink(missing_ok=True)


__all__ = ["cache_folder", "load_dictionary"]
