"""A session observer that keeps what the experiments report: decimated traces and run integrals."""

from __future__ import annotations

import math

import numpy as np

from mus_hil.control.base import ModelCompensation
from mus_hil.session import CycleRecord, SessionObserver


class TraceObserver(SessionObserver):
    """Keeps every `every`-th tracking cycle and integrates the paper's utility over the run.

    The integral cost is J = ∫ (ĖᵀQĖ + ũᵀRũ) dt over the tracking phase, with ũ = τ − u1 − u2 the
    part of the sent torque beyond the paper's model compensation (computed here with the nominal
    ModelCompensation for every controller alike, so the figure is comparable across laws).
    """

    def __init__(self, compensation: ModelCompensation, q: np.ndarray, r: np.ndarray, dt: float,
                 every: int = 10) -> None:
        self.compensation = compensation
        self.q = q
        self.r = r
        self._q, self._r = [float(v) for v in q], [float(v) for v in r]   # plain floats: once per cycle
        self.dt = dt
        self.every = every
        self.integral_cost = 0.0
        self.tracking_start: float | None = None
        self.time: list[float] = []
        self.position: list[tuple[float, ...]] = []
        self.desired: list[tuple[float, ...]] = []
        self.torque: list[tuple[float, ...]] = []
        self.weights: list[list[float]] = []
        self.events: list[tuple[str, str]] = []
        self.tracking_cycles = 0
        self.triggers = 0                   # event-triggered laws: triggering instants while tracking
        self._count = 0

    def on_cycle(self, record: CycleRecord) -> None:
        if not record.tracking:
            return
        m, ref = record.measurement, record.reference
        if self.tracking_start is None:
            self.tracking_start = record.time
        u1 = self.compensation.u1(m, ref)
        u2 = self.compensation.u2(ref)
        cost = 0.0
        for qi, ri, v, vd, tau, a, b in zip(self._q, self._r, m.velocity, ref.velocity, record.torque, u1, u2):
            extra = tau - a - b
            cost += qi * (v - vd) ** 2 + ri * extra * extra
        self.integral_cost += cost * self.dt
        self.tracking_cycles += 1
        if record.output.internals.get("event"):
            self.triggers += 1
        if self._count % self.every == 0:
            self.time.append(record.time - self.tracking_start)
            self.position.append(m.position)
            self.desired.append(ref.position)
            self.torque.append(record.torque)
            w = record.output.internals.get("critic_weights")
            if w is not None:
                self.weights.append(list(w))
        self._count += 1

    def on_event(self, kind: str, message: str) -> None:
        self.events.append((kind, message))

    def weight_convergence_time(self, tolerance: float = 0.05) -> float | None:
        """First tracking time after which ‖Ŵ(t) − Ŵ_end‖ <= tolerance·‖Ŵ_end‖ for the rest of the run."""
        if not self.weights:
            return None
        w = np.array(self.weights)
        final = w[-1]
        band = tolerance * max(float(np.linalg.norm(final)), 1e-12)
        outside = np.nonzero(np.linalg.norm(w - final, axis=1) > band)[0]
        if outside.size == 0:
            return 0.0
        last = int(outside[-1])
        return self.time[last + 1] if last + 1 < len(self.time) else math.nan

    def arrays(self) -> dict[str, np.ndarray]:
        return {"time": np.array(self.time), "position": np.array(self.position),
                "desired": np.array(self.desired), "torque": np.array(self.torque),
                "weights": np.array(self.weights)}
