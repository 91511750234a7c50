"""Runs the arm simulator on a Port: receive, react, send; tick when idle. The I/O edge."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from firmware_sim.families import EmulatedArm
from mus_hil.ports import Port

# A receive returning this much later than asked: this process was not running -- assumption
# (the 1 ms tick is kept within a few ms here; starved by other processes it can be seconds).
STALL_S = 0.05


class SimRunner:
    def __init__(self, port: Port, arm: EmulatedArm, *, clock: Callable[[], float] = time.monotonic,
                 tick_interval: float = 0.001, epoch_clock: Callable[[], float] = time.time) -> None:
        self.port = port
        self.arm = arm
        self.clock = clock
        self.epoch = epoch_clock            # the clock of the bus's frame time stamps
        self.tick_interval = tick_interval
        self.stop_event = threading.Event()
        self.frames_in = 0
        self.frames_out = 0
        self.error: BaseException | None = None

    def run(self) -> None:
        """Serve until `stop()`. Exceptions are kept in `error` for the owner to report."""
        try:
            self._send(self.arm.boot(self.clock()))
            next_tick = self.clock()
            waits = getattr(self.arm, "tick_waits_for_answer", False)
            while not self.stop_event.is_set():
                asked = self.clock()
                frame = self.port.recv(self.tick_interval)
                now = self.clock()
                if now - asked > self.tick_interval + STALL_S:
                    self.arm.excuse_stall(now - asked - self.tick_interval)
                if frame is not None:
                    self.frames_in += 1
                    answer = self.arm.handle(frame, self._event_time(frame, now))
                    self._send(answer)
                    if answer and waits and now < next_tick + self.tick_interval:
                        continue        # the receiver of the answer runs first; the tick at the next wake-up
                if now >= next_tick:
                    self._send(self.arm.tick(now))
                    next_tick = now + self.tick_interval
        except BaseException as exc:  # reported by the owner; a sim thread must not die silently
            self.error = exc

    def _event_time(self, frame, now: float) -> float:
        """Realtime: when the frame was on the bus, on our clock (a real module reacts within
        microseconds; this thread may get to it later). Lockstep: now."""
        if self.arm.mode != "realtime" or not frame.timestamp:
            return now
        age = self.epoch() - frame.timestamp
        return now - age if 0.0 < age < 1.0 else now

    def _send(self, frames) -> None:
        for frame in frames:
            self.port.send(frame)
            self.frames_out += 1

    def stop(self) -> None:
        self.stop_event.set()


def start_in_thread(runner: SimRunner) -> threading.Thread:
    thread = threading.Thread(target=runner.run, name="firmware-sim", daemon=True)
    thread.start()
    return thread
