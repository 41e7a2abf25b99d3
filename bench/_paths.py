"""Imported first by every benchmark script: make the repository importable, and take the
``bench/`` folder itself off ``sys.path``, where ``bench/can.py`` would shadow python-can."""

from __future__ import annotations

import sys
from pathlib import Path

_HERE = Path(__file__).resolve().parent
sys.path[:] = [entry for entry in sys.path if Path(entry or ".").resolve() != _HERE]
for entry in (_HERE.parent, _HERE.parent / "tests"):
    if str(entry) not in sys.path:
        sys.path.insert(0, str(entry))
