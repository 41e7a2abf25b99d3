"""The figures every benchmark prints for a measure: median and p95 [ms] (and, for the measures
whose tail matters, p99 and the maximum), one dict per line."""

from __future__ import annotations

import numpy as np


def timing(name: str, seconds, *, tail: bool = False, **extra) -> dict:
    """``{"measure": name, "median_ms", "p95_ms", **extra}`` of durations given in seconds; with
    ``tail`` also ``p99_ms`` and ``max_ms``."""
    ms = np.asarray(seconds, dtype=float) * 1e3
    figures = {"median_ms": round(float(np.median(ms)), 4), "p95_ms": round(float(np.percentile(ms, 95)), 4)}
    if tail:
        figures |= {"p99_ms": round(float(np.percentile(ms, 99)), 4), "max_ms": round(float(ms.max()), 4)}
    return {"measure": name, **figures, **extra}
