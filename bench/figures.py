"""The figures every benchmark prints for a measure: median and p95 [ms], one dict per line."""

from __future__ import annotations

import numpy as np


def timing(name: str, seconds, **extra) -> dict:
    """``{"measure": name, "median_ms", "p95_ms", **extra}`` of durations given in seconds."""
    ms = np.asarray(seconds, dtype=float) * 1e3
    return {
        "measure": name,
        "median_ms": round(float(np.median(ms)), 4),
        "p95_ms": round(float(np.percentile(ms, 95)), 4),
        **extra,
    }
