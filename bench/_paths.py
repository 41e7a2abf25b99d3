"""Imported first by every benchmark script: make the repository importable, take the
``bench/`` folder itself off ``sys.path``, where ``bench/can.py`` would shadow python-can, and
run single-threaded BLAS as ``omni-agent`` does (robot_agent/cli.py): a benchmark measures the
agent's conditions, and OpenBLAS threads that spin between small calls made a 160 × 160 Cholesky
take 5 ms instead of 0.1 ms."""

from __future__ import annotations

import os
import sys
from pathlib import Path

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")  # before numpy is imported

_HERE = Path(__file__).resolve().parent
sys.path[:] = [entry for entry in sys.path if Path(entry or ".").resolve() != _HERE]
for entry in (_HERE.parent, _HERE.parent / "tests"):
    if str(entry) not in sys.path:
        sys.path.insert(0, str(entry))
