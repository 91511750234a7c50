"""Tracking metrics over the tracking phase of a run. Pure."""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class TrackingMetrics:
    n_joints: int
    samples: int = 0
    sum_sq_error: list[float] = field(default_factory=list)
    sum_sq_torque: list[float] = field(default_factory=list)
    max_abs_error: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        n = self.n_joints
        self.sum_sq_error = self.sum_sq_error or [0.0] * n
        self.sum_sq_torque = self.sum_sq_torque or [0.0] * n
        self.max_abs_error = self.max_abs_error or [0.0] * n

    def add(self, error: tuple[float, ...] | list[float], torque: tuple[float, ...] | list[float]) -> None:
        self.samples += 1
        for i, (e, u) in enumerate(zip(error, torque)):
            self.sum_sq_error[i] += e * e
            self.sum_sq_torque[i] += u * u
            if abs(e) > self.max_abs_error[i]:
                self.max_abs_error[i] = abs(e)

    def rms_error(self) -> list[float]:
        return [math.sqrt(s / self.samples) if self.samples else float("nan") for s in self.sum_sq_error]

    def rms_torque(self) -> list[float]:
        return [math.sqrt(s / self.samples) if self.samples else float("nan") for s in self.sum_sq_torque]

    def as_dict(self) -> dict[str, object]:
        return {"rms_error_rad": self.rms_error(), "rms_torque_nm": self.rms_torque(),
                "max_error_rad": list(self.max_abs_error), "samples": self.samples}
