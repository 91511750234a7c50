"""The control-law interface: a pure step from measurements and reference to motor torques."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from mus_hil.rig import NominalModule, RigConfig
from mus_hil.trajectory import Reference
from mus_hil.model import friction_torque


@dataclass(frozen=True, slots=True)
class Measurement:
    """One cycle's feedback, per joint: encoder position and velocity, link-side joint torque."""

    position: tuple[float, ...]
    velocity: tuple[float, ...]
    joint_torque: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class ControlOutput:
    torque: tuple[float, ...]                       # motor side, N·m
    internals: dict[str, object] = field(default_factory=dict)   # u1/u2/u3, critic weights, ...


class ControlLaw(Protocol):
    name: str

    def step(self, t: float, measurement: Measurement, reference: Reference) -> ControlOutput:
        """One cycle. No I/O; may update the law's own state (e.g. critic weights)."""
        ...


class ModelCompensation:
    """u1 and u2 of the paper (eq. 17, 26), from the nominal module estimates.

    u1_i = F̂_i(θ_i, θ̇_i) + θ̈_d,i / g_i + τ_s,i / γ_i    (friction, inertia feed-forward, measured
                                                         joint torque: no link model needed)
    u2_i = I_m,i Σ_{k<i} Λ̂_ki θ̈_d,k                     (rotor coupling from the other joints'
                                                         *desired* accelerations: decentralised)
    """

    def __init__(self, modules: tuple[NominalModule, ...]) -> None:
        self.modules = modules

    def u1(self, measurement: Measurement, reference: Reference) -> list[float]:
        out = []
        for i, m in enumerate(self.modules):
            friction = friction_torque(m.friction, measurement.position[i], measurement.velocity[i],
                                       m.sign_velocity)
            out.append(friction + reference.acceleration[i] / m.input_gain
                       + measurement.joint_torque[i] / m.gear_ratio)
        return out

    def u2(self, reference: Reference) -> list[float]:
        out = []
        for i, m in enumerate(self.modules):
            out.append(m.rotor_inertia * sum(lam * reference.acceleration[k]
                                             for k, lam in enumerate(m.coupling)))
        return out


def nominal_modules(rig: RigConfig) -> tuple[NominalModule, ...]:
    return tuple(m.nominal for m in rig.modules)
