"""How long the controller has been silent, as an emulated arm's nodes judge it.

Every drive family's arm needs the same two wall-clock judgements between the controller's
frames, and the same excuse for this process's own stalls:

- realtime: a controller silent for more than LATE_PERIODS periods is late or dead, and the arm
  moves on under its last command on the wall clock (the nodes' command watchdogs and limits must
  see that, else a dead controller's torque would stay);
- lockstep: the plant waits for the controller, so only the idle watchdog (wall clock, the rig's
  `idle_watchdog_s`) says it is gone; a stall of the simulator itself (VM, CPU starvation) is not
  the controller's silence, so it is excused.

What each family does when one of them holds (which faults, which frames) stays in its arm.
"""

from __future__ import annotations

from collections import Counter

LATE_PERIODS = 2        # realtime: silent longer than this many periods is late


class ControllerSilence:
    """The time of the controller's last frame, and what its silence since then means."""

    def __init__(self, mode: str, period: float, idle_watchdog: float, counters: Counter[str]) -> None:
        self.mode = mode
        self.period = period
        self.idle_watchdog = idle_watchdog
        self.counters = counters          # the arm's link counters: `stalls_excused`
        self.last: float | None = None

    def heard(self, now: float) -> None:
        """A frame from the controller arrived at `now`."""
        self.last = now

    def late(self, now: float) -> bool:
        """Realtime: silent for more than LATE_PERIODS periods (never before its first frame)."""
        last = self.last
        return self.mode == "realtime" and last is not None and now - last > LATE_PERIODS * self.period

    def idle(self, now: float) -> float | None:
        """Lockstep: the seconds of silence once they exceed the idle watchdog, else None."""
        last = self.last
        if self.mode != "lockstep" or last is None or now - last <= self.idle_watchdog:
            return None
        return now - last

    def excuse(self, seconds: float) -> None:
        """Lockstep: this process did not run for `seconds`; that silence is not the controller's."""
        if self.mode == "lockstep" and self.last is not None:
            self.last += seconds
            self.counters["stalls_excused"] += 1
