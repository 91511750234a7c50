"""Timing helpers for a noisy shared machine: interleaved repeats, best-of, percentiles."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence


def per_call_us(function: Callable[[], object], calls: int) -> float:
    """Mean wall time of one call, µs, over `calls` back-to-back calls."""
    started = time.perf_counter()
    for _ in range(calls):
        function()
    return (time.perf_counter() - started) / calls * 1e6


def best_interleaved(candidates: dict[str, Callable[[], object]], calls: int, repeats: int) -> dict[str, float]:
    """Per-call µs of each candidate, the best of `repeats` rounds, candidates alternating in
    every round so that a noisy neighbour slows them alike (the figures are compared as ratios)."""
    best = {name: math.inf for name in candidates}
    for _ in range(repeats):
        for name, function in candidates.items():
            best[name] = min(best[name], per_call_us(function, calls))
    return best


def percentile(values: Sequence[float], fraction: float) -> float:
    """Nearest-rank percentile (no interpolation: a reported p99 is a sample that happened)."""
    if not values:
        return math.nan
    ordered = sorted(values)
    rank = max(1, math.ceil(fraction * len(ordered)))
    return ordered[rank - 1]


def ratio(value: float, reference: float) -> float:
    return value / reference if reference else math.nan
