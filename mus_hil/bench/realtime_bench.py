"""Realtime loop lateness vs a bare timer loop on the same schedule, measured in the same run.

Lateness of cycle k = the wall time at which SYNC k is handed to the bus minus its scheduled
time t_0 + k·T (drift-free schedule, t_0 the first SYNC). The bare loop waits the same way as
the session (monotonic clock, `time.sleep` for the remaining delay) and does nothing else, so
the difference is what the service adds: feedback, control law, commands, the simulator thread.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from mus_hil.bench.timing import percentile
from mus_hil.errors import MusHilError
from mus_hil.protocol import Protocol
from mus_hil.protocol.definition import COB_SYNC
from mus_hil.rig import RigConfig
from mus_hil.runs import RunOptions, run_simulated


class _SyncClock:
    """Wraps the session's port: notes the monotonic time each SYNC is handed on."""

    def __init__(self, port) -> None:
        self.port = port
        self.times: list[float] = []

    def send(self, frame) -> None:
        if frame.arbitration_id == COB_SYNC:
            self.times.append(time.monotonic())
        self.port.send(frame)

    def recv(self, timeout):
        return self.port.recv(timeout)


def lateness_us(times: list[float], period: float) -> list[float]:
    origin = times[0]
    return [(t - origin - k * period) * 1e6 for k, t in enumerate(times)]


def bare_timer_loop(cycles: int, period: float, *, clock: Callable[[], float] = time.monotonic,
                    sleep: Callable[[float], None] = time.sleep) -> list[float]:
    """Lateness (µs) of a loop that only waits for each slot of the schedule."""
    times = []
    next_slot = clock()
    for _ in range(cycles):
        delay = next_slot - clock()
        if delay > 0:
            sleep(delay)
        times.append(clock())
        next_slot += period
    return lateness_us(times, period)


def realtime_loop(rig: RigConfig, protocol: Protocol, duration: float, bus: str) -> tuple[list[float], dict]:
    holder: dict[str, _SyncClock] = {}

    def hook(session) -> None:
        holder["clock"] = session.port = _SyncClock(session.port)

    result = run_simulated(rig, protocol, RunOptions(mode="realtime", duration=duration, bus=bus),
                           session_hook=hook)
    if not result.completed:
        raise MusHilError(f"bench: realtime run stopped: {result.reason}")
    return lateness_us(holder["clock"].times, rig.cycle_period), result.counters


def _summary(prefix: str, values: list[float]) -> dict[str, float]:
    return {f"{prefix}latency_p50_us": percentile(values, 0.50), f"{prefix}latency_p99_us": percentile(values, 0.99),
            f"{prefix}latency_max_us": max(values), f"{prefix}latency_cycles": len(values)}


def bench_realtime(rig: RigConfig, protocol: Protocol, *, duration: float, bus: str,
                   notes: dict[str, str]) -> dict[str, object]:
    """The realtime loop (simulator and controller in this process, virtual bus), then the bare
    loop for as many cycles; the first 10 % of each is warm-up and left out. A realtime run that
    stops early leaves the realtime figures empty (with the reason in `notes`)."""
    cycles = round((rig.trajectory.approach_s + duration) / rig.cycle_period) + 1
    try:
        loop, counters = realtime_loop(rig, protocol, duration, bus)
    except MusHilError as exc:
        notes["latency_p99_us"] = str(exc)
        loop, counters = [], {}
    bare = bare_timer_loop(len(loop) or cycles, rig.cycle_period)
    skip = len(bare) // 10
    out = _summary("bare_", bare[skip:])
    if loop:
        out |= _summary("", loop[skip:])
        out["latency_added_percent"] = 100.0 * (out["latency_p50_us"] - out["bare_latency_p50_us"]) \
            / out["bare_latency_p50_us"]
    else:
        out |= {"latency_p50_us": None, "latency_p99_us": None, "latency_max_us": None, "latency_cycles": 0,
                "latency_added_percent": None}
    out["realtime_late_cycles"] = counters.get("late_cycles", 0)
    out["realtime_deadline_misses"] = counters.get("deadline_misses", 0)
    return out
