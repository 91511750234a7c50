"""Joint-module sensors as the firmware sees them (pure, seeded, no I/O)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["Encoder", "TorqueSensor"]


class Encoder:
    """Multi-turn absolute joint encoder with ``counts_per_rev`` ticks per joint turn.

    The reported angle is ``floor(θ / resolution) · resolution`` (a tick count, so up to one
    count below the truth). Velocity is what the firmware computes: the backward difference
    of successive quantized positions over the sample period; the first sample reports 0.
    """

    def __init__(self, counts_per_rev: int = 2**19, period: float = 1e-3) -> None:
        if counts_per_rev < 1 or period <= 0.0:
            raise ValueError("counts_per_rev must be >= 1 and period > 0")
        self.counts_per_rev = int(counts_per_rev)
        self.period = float(period)
        self.resolution = 2.0 * math.pi / self.counts_per_rev
        self._last: int | None = None

    def counts(self, theta: float) -> int:
        """Tick count for joint angle ``theta`` (rad)."""
        return math.floor(theta / self.resolution)

    def quantize(self, theta: float) -> float:
        """Quantized angle, rad."""
        return self.counts(theta) * self.resolution

    def sample(self, theta: float, period: float | None = None) -> tuple[float, float]:
        """One firmware sample: (quantized angle rad, backward-difference velocity rad/s)."""
        c = self.counts(theta)
        dt = self.period if period is None else period
        vel = 0.0 if self._last is None else (c - self._last) * self.resolution / dt
        self._last = c
        return c * self.resolution, vel

    def reset(self) -> None:
        """Forget the previous sample (e.g. after a node reset)."""
        self._last = None


class TorqueSensor:
    """Link-side torque sensor: reading = τ_s + offset + N(0, noise_std²)."""

    def __init__(self, offset: float, noise_std: float, rng: np.random.Generator) -> None:
        if noise_std < 0.0:
            raise ValueError("noise_std must be >= 0")
        self.offset = float(offset)
        self.noise_std = float(noise_std)
        self.rng = rng

    def read(self, tau_s: float) -> float:
        """Measured torque, N·m."""
        noise = self.noise_std * self.rng.standard_normal() if self.noise_std else 0.0
        return float(tau_s) + self.offset + noise
