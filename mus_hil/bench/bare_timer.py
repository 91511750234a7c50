"""The reference of the realtime figures: a bare timer loop, nothing but the session's own timer.

Same process set-up as `--mode realtime` (SCHED_FIFO, affinity, locked memory, GC policy from the
rig's [realtime] section), same DriftFreeTimer (sleep, then spin), same lateness histogram; the
loop body is empty, so its lateness is the floor the machine gives any Python loop.
Run as `python -m mus_hil.bench.bare_timer CYCLES [RIG]`: prints one JSON line.
"""

from __future__ import annotations

import json
import sys
import time

from mus_hil.cycle_clock import DriftFreeTimer
from mus_hil.realtime_setup import apply_process_setup, gc_paused
from mus_hil.rig import RigConfig, load_rig
from mus_hil.timing import LatencyHistogram


def bare_timer_lateness(rig: RigConfig, cycles: int) -> dict[str, object]:
    """SYNC-lateness summary (µs, like the session's) of `cycles` empty slots."""
    histogram = LatencyHistogram()
    timer = DriftFreeTimer(rig.cycle_period, time.monotonic, time.sleep, spin=rig.realtime.spin)
    skipped = 0
    with gc_paused(rig.realtime.gc):
        timer.start()
        for _ in range(cycles):
            slot = timer.next_slot()
            histogram.add(time.monotonic() - slot.due)
            skipped += slot.skipped
    return histogram.summary_us() | {"skipped": skipped}


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    rig = load_rig(args[1] if len(args) > 1 else None)
    setup = apply_process_setup(rig.realtime)
    print(json.dumps(bare_timer_lateness(rig, int(args[0])) | {"process_setup": setup.as_dict()}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
