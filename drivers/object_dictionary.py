"""Loading a drive's object dictionary (maxon's DCF) for one node id, parsed once per file.

canopen's ``import_od`` parses the DCF with ``configparser``: about 40 ms for maxon's EPOS4 file
on a desktop core (3,300 variables), and every node needs its own copy (its COB-IDs depend on the
node id, and a local node writes values into it). A bank of three drives and their simulation
parsed it six times per start, 0.45 s of a test rig's set-up and several seconds under emulation.
:func:`load_dictionary` parses each (file, node id) once and hands out independent copies
(unpickled from the first parse: about 2 ms).

The memo is a cache of a pure function of the file's bytes and the node id, keyed also by the
file's modification time and size, so an edited DCF is parsed again; it holds no state that
changes what a caller gets.
"""

from __future__ import annotations

import functools
import pickle
from pathlib import Path

import canopen


def load_dictionary(dcf: str | Path, node_id: int) -> canopen.ObjectDictionary:
    """A fresh object dictionary of ``dcf`` for ``node_id`` ($NODEID resolved), the caller's to
    change. Raises what ``canopen.import_od`` raises for a missing or malformed file."""
    path = Path(dcf).resolve()
    stat = path.stat()
    return pickle.loads(_parsed(str(path), stat.st_mtime_ns, stat.st_size, node_id))


@functools.lru_cache(maxsize=32)
def _parsed(path: str, mtime_ns: int, size: int, node_id: int) -> bytes:
    return pickle.dumps(canopen.import_od(path, node_id=node_id))


__all__ = ["load_dictionary"]
