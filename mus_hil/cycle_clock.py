"""Where a realtime cycle's SYNC comes from.

Two sources, picked by `[realtime] sync` in the rig file:

- **timer** (every bus): the controller sends SYNC k itself at start + k·T, absolute deadlines
  on the monotonic clock, so errors never accumulate (no drift). It sleeps until `spin` seconds
  before the deadline and spins the rest: on the reference machine (2 vCPU x86_64, shared)
  `time.sleep` wakes ~100 µs late at the median and 0.3–0.75 ms late at the 99th percentile;
  with a 200 µs spin the median lateness is 0 and p99 40–90 µs, for ~20 % of one core (measured,
  see docs/deploy.md). When the controller wakes up more than half a period late it does not
  burst SYNCs to catch up: it goes on with the latest slot less than half a period behind (or
  the next one ahead), counts the slots it gave up as deadline misses, and the nodes' sampling
  stays on the grid.
- **periodic** (SocketCAN; `auto` picks it there): python-can's `send_periodic`, which on
  SocketCAN is the kernel's broadcast manager (BCM), so SYNC timing does not depend on Python at
  all. The SYNC counter (1..240) must still increment: the BCM cannot change a byte by itself and
  python-can's `modifier_callback` would silently fall back to a Python thread, so the task is
  given the whole sequence of 240 SYNC frames (counters 1..240) and the kernel cycles through
  it, one frame per period. The controller then sees each SYNC on its own raw socket (the kernel
  loops BCM frames back to other sockets) and runs the cycle from it; the counter tells it which
  slot it is and how many SYNCs it missed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from mus_hil.protocol.sync_window import SYNC_COUNTER_MAX   # CiA 301 SYNC counter overflow (1..240)



@dataclass(frozen=True, slots=True)
class Slot:
    index: int          # slot k since the timer's start: SYNC k is due at start + k·T
    due: float          # scheduled time on the timer's clock
    skipped: int        # slots given up since the previous one (we woke up too late for them)


class DriftFreeTimer:
    """SYNC slots at start + k·T on a monotonic clock: sleep to shortly before, then spin."""

    def __init__(self, period: float, clock: Callable[[], float], sleep: Callable[[float], None],
                 spin: float = 0.0, late_limit: float | None = None) -> None:
        self.period = period
        self.clock = clock
        self.sleep = sleep
        self.spin = spin
        self.late_limit = period / 2 if late_limit is None else late_limit
        # Called once a slot, in the spin before it is due: work that must not fall into the cycle.
        self.before_due: Callable[[], None] | None = None
        self._origin = 0.0
        self._next = 0
        self._started = False

    def start(self, now: float | None = None) -> None:
        """Slot 0 is due at `now` (default: the clock's now)."""
        self._origin = self.clock() if now is None else now
        self._next = 0
        self._started = True

    def resume(self) -> int:
        """Go on with the same grid from the first slot not yet past (slots in between are not
        misses: nobody needed them); starts the timer if needed. Returns that slot's index."""
        if not self._started:
            self.start()
            return 0
        self._next = max(self._next, math.ceil((self.clock() - self._origin) / self.period - 1e-9))
        return self._next

    def next_slot(self) -> Slot:
        """Wait for the next slot's due time and return it (late slots are skipped, not bursted)."""
        index = self._next
        skipped = 0
        while True:
            due = self._origin + index * self.period
            now = self.clock()
            if now - due > self.late_limit:
                # The latest slot if it is still less than late_limit behind, else the next one.
                latest = math.floor((now - self._origin) / self.period)
                if now - (self._origin + latest * self.period) > self.late_limit:
                    latest += 1
                skipped += latest - index
                index = latest
                due = self._origin + index * self.period
            self._wait_until(due)
            if self.clock() - due <= self.late_limit:
                break
            # Woke up too late for this slot after all (a stall in the sleep): give it up too.
        self._next = index + 1
        return Slot(index, due, skipped)

    def _wait_until(self, due: float) -> None:
        remaining = due - self.clock() - self.spin
        if remaining > 0:
            self.sleep(remaining)
        if self.before_due is not None and self.spin > 0 and self.clock() < due:
            self.before_due()
        if self.spin > 0:
            while self.clock() < due:
                pass


class SyncCounter:
    """Slot index from received SYNC counters (1..240, wrapping): a gap is SYNCs we never saw."""

    def __init__(self, maximum: int = SYNC_COUNTER_MAX) -> None:
        self.maximum = maximum
        self._last: int | None = None
        self.index = -1

    def reset(self) -> None:
        self._last = None
        self.index = -1

    def advance(self, counter: int) -> tuple[int, int] | None:
        """(slot index, SYNCs missed before this one) for a received SYNC counter; None for a
        repeat of the previous counter (a duplicated frame, not 240 lost SYNCs)."""
        if self._last is None or not 1 <= counter <= self.maximum:
            step = 1
        else:
            step = (counter - self._last) % self.maximum
            if step == 0:
                return None
        self._last = counter
        self.index += step
        return self.index, step - 1
