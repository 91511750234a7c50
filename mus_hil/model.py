"""The joint-module model shared by the plant (truth) and the controllers (nominal estimates)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class FrictionParams:
    """Lumped joint friction, paper eq. 3, as motor-side torque (N·m) vs joint velocity (rad/s)."""

    viscous: float                    # f_b  N·m·s/rad
    coulomb: float                    # f_c  N·m
    stribeck: float                   # f_s  N·m (static minus Coulomb)
    stribeck_shape: float             # f_tau s²/rad²
    position_amplitude: float = 0.0   # f_p = A·sin(position_frequency·θ)·sgn(θ̇)
    position_frequency: float = 1.0   # rad⁻¹


def smooth_sign(velocity: float, sign_velocity: float) -> float:
    """sgn() regularised as tanh(v / v_s): continuous through zero velocity."""
    return math.tanh(velocity / sign_velocity)


def friction_torque(p: FrictionParams, theta: float, theta_dot: float, sign_velocity: float) -> float:
    """F(θ, θ̇) = f_b θ̇ + (f_c + f_s exp(−f_tau θ̇²) + f_p(θ)) sgn(θ̇)."""
    level = (p.coulomb + p.stribeck * math.exp(-p.stribeck_shape * theta_dot * theta_dot)
             + p.position_amplitude * math.sin(p.position_frequency * theta))
    return p.viscous * theta_dot + level * smooth_sign(theta_dot, sign_velocity)
