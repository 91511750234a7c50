"""Cycle timing: per-cycle time stamps, constant-memory latency histograms, deadline misses. Pure.

Every cycle of a run is stamped on the session clock (monotonic, seconds): SYNC sent (or seen),
last JointState received, control law done, last command sent. The statistics keep histograms
rather than samples, so an hour at 1 kHz costs the same memory as five seconds.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from itertools import accumulate
from dataclasses import dataclass

NAN = float("nan")

# The latencies reported, as (key, description). All in microseconds in the summary.
LATENCIES = (
    ("sync_lateness", "SYNC sent after its scheduled time (timer SYNC only)"),
    ("sync_to_feedback", "SYNC -> last node's JointState received"),
    ("compute", "last JointState -> control law done"),
    ("feedback_to_command", "last JointState -> last command frame sent"),
    ("sync_to_command", "SYNC -> last command frame sent (must stay below the period)"),
)


@dataclass(slots=True)
class CycleTiming:
    """One cycle's stamps on the session clock; NaN where a stamp does not apply."""

    cycle: int              # slot index k: SYNC k is due at start + k*T
    due: float              # scheduled SYNC time (NaN when SYNC comes from elsewhere)
    sync: float             # SYNC sent by us, or seen on the bus
    feedback: float         # last expected JointState received (NaN: feedback deadline missed)
    computed: float
    command: float          # last command frame sent
    skipped: int = 0        # slots that passed without a SYNC/cycle before this one
    miss: str = ""          # "" on time, else "feedback" or "overrun"


class LatencyHistogram:
    """Fixed-width bins (default 1 µs up to 50 ms) plus an overflow count; exact max and mean."""

    def __init__(self, resolution: float = 1e-6, limit: float = 0.05) -> None:
        self.resolution = resolution
        self.bins = [0] * (int(round(limit / resolution)) + 1)   # last bin: overflow
        self.count = 0
        self.total = 0.0
        self.max = NAN

    def add(self, value: float) -> None:
        if value != value:          # NaN: the stamp did not apply this cycle
            return
        value = max(value, 0.0)
        index = int(value / self.resolution)
        last = len(self.bins) - 1
        self.bins[index if index < last else last] += 1
        self.count += 1
        self.total += value
        if not value <= self.max:   # also true while max is NaN
            self.max = value

    def percentile(self, p: float) -> float:
        """Upper edge of the bin holding the p-th percentile (0..100); the exact max above the range."""
        return self.percentiles((p,))[0]

    def percentiles(self, ps: tuple[float, ...]) -> list[float]:
        """percentile(p) for each p, from one cumulative pass over the bins."""
        if not self.count:
            return [NAN for _ in ps]
        cumulative = list(accumulate(self.bins))
        last = len(self.bins) - 1
        out = []
        for p in ps:
            index = bisect_left(cumulative, max(1, math.ceil(p / 100.0 * self.count)))
            out.append(self.max if index >= last else min((index + 1) * self.resolution, self.max))
        return out

    def summary_us(self) -> dict[str, float | int | None]:
        def us(value: float) -> float | None:
            return None if value != value else round(value * 1e6, 1)
        p50, p90, p99, p99_9 = self.percentiles((50, 90, 99, 99.9))
        return {"count": self.count, "mean": us(self.total / self.count if self.count else NAN),
                "p50": us(p50), "p90": us(p90), "p99": us(p99), "p99_9": us(p99_9), "max": us(self.max)}


class TimingStats:
    """Aggregates CycleTiming records: latency histograms, deadline misses, misses in a row."""

    def __init__(self, period: float, miss_limit: int) -> None:
        self.period = period
        self.miss_limit = miss_limit
        self.histograms = {key: LatencyHistogram() for key, _ in LATENCIES}
        self._in_order = tuple(self.histograms[key] for key, _ in LATENCIES)
        self.cycles = 0             # cycles run (a SYNC and a command)
        self.skipped = 0            # slots with no cycle at all (the controller was late)
        self.feedback_misses = 0
        self.overruns = 0
        self.in_a_row = 0
        self.worst_in_a_row = 0
        self.window_worst = NAN     # worst SYNC -> command since the last take_window()
        self.window_cycles = 0

    def skip(self, slots: int) -> None:
        """Slots that passed without a cycle and with no cycle after them in the run (a stall
        over its end): misses like the skipped slots `record` counts."""
        self.skipped += slots

    @property
    def deadline_misses(self) -> int:
        """Slots that did not get a fresh command in time: skipped + feedback misses + overruns."""
        return self.skipped + self.feedback_misses + self.overruns

    def record(self, timing: CycleTiming) -> int:
        """Add one cycle; returns the run of deadline misses in a row that ends with this cycle
        (skipped slots before it included), so a long stall is seen even when this cycle made it."""
        total = timing.command - timing.sync
        values = (timing.sync - timing.due, timing.feedback - timing.sync, timing.computed - timing.feedback,
                  timing.command - timing.feedback, total)
        for histogram, value in zip(self._in_order, values):     # LatencyHistogram.add, inline
            if value != value:          # NaN: the stamp did not apply this cycle
                continue
            if value < 0.0:
                value = 0.0
            bins = histogram.bins
            index = int(value / histogram.resolution)
            last = len(bins) - 1
            bins[index if index < last else last] += 1
            histogram.count += 1
            histogram.total += value
            if not value <= histogram.max:
                histogram.max = value
        self.cycles += 1
        self.window_cycles += 1
        if not total <= self.window_worst:
            self.window_worst = total
        self.skipped += timing.skipped
        if timing.miss == "feedback":
            self.feedback_misses += 1
        elif timing.miss == "overrun":
            self.overruns += 1
        run = self.in_a_row + timing.skipped + (1 if timing.miss else 0)
        self.in_a_row = run if timing.miss else 0
        self.worst_in_a_row = max(self.worst_in_a_row, run)
        return run

    def take_window(self) -> tuple[int, float]:
        """(cycles, worst SYNC -> command) since the previous call; for the live status line."""
        window = (self.window_cycles, self.window_worst)
        self.window_cycles, self.window_worst = 0, NAN
        return window

    def miss_fraction(self) -> float:
        slots = self.cycles + self.skipped
        return self.deadline_misses / slots if slots else 0.0

    def as_dict(self) -> dict[str, object]:
        return {
            "cycles": self.cycles, "period_s": self.period,
            "deadline_misses": self.deadline_misses, "miss_fraction": round(self.miss_fraction(), 6),
            "skipped_cycles": self.skipped, "feedback_misses": self.feedback_misses,
            "overruns": self.overruns, "max_misses_in_a_row": self.worst_in_a_row,
            "miss_limit_in_a_row": self.miss_limit,
            "latency_us": {key: self.histograms[key].summary_us() for key, _ in LATENCIES},
        }
