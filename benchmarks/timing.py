"""Repeated timing: medians with their spread, and paired ratios measured in the same run."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


@dataclass
class Stat:
    """Median of repeated measurements [s, or whatever the values are] with their spread."""

    values: list[float] = field(default_factory=list)

    def add(self, value: float) -> None:
        self.values.append(float(value))

    @property
    def n(self) -> int:
        return len(self.values)

    @property
    def median(self) -> float:
        return statistics.median(self.values) if self.values else float("nan")

    @property
    def lo(self) -> float:
        return min(self.values) if self.values else float("nan")

    @property
    def hi(self) -> float:
        return max(self.values) if self.values else float("nan")

    def to_dict(self) -> dict[str, Any]:
        """median, min, max, n, spread = (max − min)/median [%] and the raw values."""
        med = self.median
        spread = 100.0 * (self.hi - self.lo) / med if self.n > 1 and med else 0.0
        return {
            "median": med,
            "min": self.lo,
            "max": self.hi,
            "n": self.n,
            "spread_pct": spread,
            "values": list(self.values),
        }


def timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    """(wall time [s], result) of one call."""
    t0 = time.perf_counter()
    result = fn()
    return time.perf_counter() - t0, result


def repeat(fn: Callable[[], Any], n: int) -> tuple[Stat, Any]:
    """Time fn n times (n >= 1); (Stat of the wall times, result of the last call)."""
    stat, result = Stat(), None
    for _ in range(max(1, n)):
        dt, result = timed(fn)
        stat.add(dt)
    return stat, result


def paired(
    fa: Callable[[], Any], fb: Callable[[], Any], n: int
) -> tuple[Stat, Stat, Stat, Any, Any]:
    """Time fa and fb alternately n times (order swapped every repeat, so a slow spell of the
    machine hits both); (Stat a, Stat b, Stat of the per-repeat ratios a/b, last results)."""
    sa, sb, sr = Stat(), Stat(), Stat()
    ra = rb = None
    for i in range(max(1, n)):
        if i % 2 == 0:
            ta, ra = timed(fa)
            tb, rb = timed(fb)
        else:
            tb, rb = timed(fb)
            ta, ra = timed(fa)
        sa.add(ta)
        sb.add(tb)
        sr.add(ta / tb if tb > 0 else float("nan"))
    return sa, sb, sr, ra, rb
