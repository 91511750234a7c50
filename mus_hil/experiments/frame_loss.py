"""Frame loss for the robustness experiment: the bus-spec faults of mus_hil.fault_injection
when that module is present, else a minimal seeded frame-dropping Port wrapper.

The fallback's decisions are a pure function of (seed, direction, frame id, how many frames of
that id went that way before), so a lockstep run and a direct run drop the same frames.
"""

from __future__ import annotations

import importlib.util
from collections import Counter

from mus_hil.protocol.messages import Frame

_MASK = (1 << 64) - 1


def bus_faults_available() -> bool:
    return importlib.util.find_spec("mus_hil.fault_injection") is not None


def _mix(x: int) -> int:
    """splitmix64 finaliser: a well-spread 64-bit hash."""
    x = (x + 0x9E3779B97F4A7C15) & _MASK
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _MASK
    return x ^ (x >> 31)


class FrameDroppingPort:
    """Drops each data frame, both directions, with probability `rate`; counts what it dropped."""

    def __init__(self, port, rate: float, seed: int) -> None:
        self.port = port
        self.rate = rate
        self.seed = seed
        self.seen: Counter[tuple[str, int]] = Counter()
        self.dropped = 0

    def _drop(self, direction: str, frame: Frame) -> bool:
        if frame.arbitration_id < 0:
            return False
        key = (direction, frame.arbitration_id)
        count = self.seen[key]
        self.seen[key] += 1
        h = _mix(_mix(self.seed * 1_000_003 + (direction == "tx")) ^ (frame.arbitration_id << 32) ^ count)
        if h / 2.0 ** 64 < self.rate:
            self.dropped += 1
            return True
        return False

    def send(self, frame: Frame) -> None:
        if not self._drop("tx", frame):
            self.port.send(frame)

    def recv(self, timeout: float | None) -> Frame | None:
        while True:
            frame = self.port.recv(timeout)
            if frame is None or not self._drop("rx", frame):
                return frame


def frame_loss_wrapper(rate: float, seed: int, holder: dict):
    """A function wrapping the session's port, recording the wrapper in holder["dropper"]."""
    def wrap(port):
        dropper = FrameDroppingPort(port, rate, seed)
        holder["dropper"] = dropper
        return dropper
    return wrap
