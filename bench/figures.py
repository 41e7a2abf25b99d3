"""The figures every benchmark prints for a measure: median and p95 [ms] (and, for the measures
whose tail matters, p99 and the maximum), one dict per line (:func:`tools.machine_pace.timing`)."""

from __future__ import annotations

from tools.machine_pace import timing

__all__ = ["timing"]
