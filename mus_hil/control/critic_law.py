"""The online adaptive-critic control law shared by acd and nzs; the game decides the rest.

u_i = u_i1 + u_i2 + û_i3 (paper 38). u1 and u2 are ModelCompensation's (friction, inertia
feed-forward, measured joint torque / γ; coupling from the other joints' desired accelerations).
With the filtered critic input z = Ė + λE, u1's inertia feed-forward uses the reference
acceleration ẍ_r = ẍ_d − λĖ, so that under the nominal model ż = g∘û3 + ψ exactly, which is the
error model the critic's Hamiltonian assumes; with the paper's velocity input λ = 0 and u1 is
the paper's.

The cycle runs in plain floats: the critic's part in a function generated for the law's sizes
(mus_hil.control.critic_kernel), the rest in short loops over the modules; n modules and m
units are a handful of numbers, where numpy's per-call cost would be most of the step. The
numpy forms (`weights`, `policy_at`, the games' and bases' methods) serve the offline policy
iteration, analysis and tests.
"""

from __future__ import annotations

import math
from operator import add, mul, sub, truediv

import numpy as np

from mus_hil.control.base import ControlOutput, Measurement, ModelCompensation, nominal_modules
from mus_hil.control.critic import GaussianBasis, QuadraticBasis
from mus_hil.control.critic_kernel import CycleShape, build_cycle
from mus_hil.control.critic_settings import CriticSettings
from mus_hil.control.design_model import CoupledDesignModel
from mus_hil.control.policy_iteration import PolicyIterationResult, policy_iteration, sample_states
from mus_hil.errors import ConfigError, SafeStop
from mus_hil.protocol.construct import fast_constructor
from mus_hil.rig import RigConfig
from mus_hil.trajectory import Reference


OUTPUT = fast_constructor(ControlOutput)     # built every cycle (see protocol/construct.py)


class CriticDiverged(SafeStop):
    """The critic weights left their bound or became non-finite: stop before the torque does."""


class CriticLaw:
    def __init__(self, name: str, compensation: ModelCompensation, game, basis: GaussianBasis,
                 settings: CriticSettings, dt: float, initial_weights: np.ndarray,
                 initialisation: PolicyIterationResult | None = None) -> None:
        self.name = name
        self.compensation = compensation
        self.game = game
        self.basis = basis
        self.settings = settings
        self.dt = dt
        self.weights = initial_weights
        self.initial_weights = np.array(initial_weights, dtype=float)
        self.initialisation = initialisation
        self.g = game.g
        self.lam = settings.lambdas
        self.rate = settings.learning_rate
        self._measured = settings.zdot == "measured"
        self._tau = settings.derivative_time_constant
        self._z_prev: list[float] | None = None
        self._zdot_filtered = [0.0] * len(self.g)
        self.design: CoupledDesignModel | None = None
        self._follows_position = False      # B̂(q) recomputed every cycle (set by build)
        # the error state's and u1's numbers as plain floats, looked up once
        self._lam = tuple(self.lam.tolist())
        self._neg_lam = tuple((-self.lam).tolist())
        self._gains = tuple(self.g.tolist())
        # β < 1: u1 feeds back only β τ_s/γ; this is the (1 − β)/γ taken back out
        gear = np.array([m.gear_ratio for m in compensation.modules])
        self._jtf_removed = None if settings.jtf_weight == 1.0 else tuple(((1.0 - settings.jtf_weight) / gear).tolist())
        self._b = None if game.b is None else np.asarray(game.b, dtype=float).ravel().tolist()
        shape = CycleShape(
            lambdas=self._lam, gains=self._gains, jtf_removed=self._jtf_removed, units=basis.units,
            critics=game.critics, coupled=game.b is not None,
            zdot_filter=(dt, dt / (self._tau + dt)) if self._measured else None,
            normalisation=settings.normalisation, learning_rate=self.rate)
        self._cycle = build_cycle(basis, game, shape, name)

    @property
    def weights(self) -> np.ndarray:
        """Ŵ, (critics, units), read-only (assign to change them); the cycle keeps them as one
        plain list, critic after critic, which it replaces at every step."""
        if self._array_of is not self._weights:
            self._array = np.array(self._weights).reshape(self._shape)
            self._array.flags.writeable = False
            self._array_of = self._weights
        return self._array

    @weights.setter
    def weights(self, value: np.ndarray) -> None:
        value = np.array(value, dtype=float)
        self._shape = value.shape
        self._weights = value.ravel().tolist()
        self._array_of = None

    @classmethod
    def build(cls, name: str, rig: RigConfig, settings: CriticSettings, game_cls) -> CriticLaw:
        modules = nominal_modules(rig)
        n = len(modules)
        if settings.centres.shape[1] != n:
            raise ConfigError(f"{rig.path}: controller.{name}.centres must have {n} coordinates each")
        g = np.array([m.input_gain for m in modules])
        game = game_cls(g, settings)
        basis = (QuadraticBasis(n) if settings.basis == "quadratic"
                 else GaussianBasis(settings.centres, settings.widths))
        design = None
        if settings.design_model == "coupled":
            design = CoupledDesignModel(rig, settings.jtf_weight)
            # offline: B̂ at the centre of the trajectory; online: at the measured position
            game.b = design.input_matrix(np.array(rig.trajectory.offset))
        result = None
        weights = np.zeros((game.critics, basis.units))
        if settings.initialisation == "policy_iteration":
            samples = sample_states(n, settings.pi_radius, settings.pi_grid)
            result = policy_iteration(game, basis, samples, settings.pi_initial_gain,
                                      settings.pi_iterations, settings.pi_tolerance)
            weights = result.weights
        law = cls(name, ModelCompensation(modules), game, basis, settings, rig.cycle_period, weights, result)
        law.design = design
        law._follows_position = design is not None and design.links is not None
        return law

    # ---- the law ---------------------------------------------------------------------------
    def error_state(self, measurement: Measurement, reference: Reference) -> tuple[list[float], list[float]]:
        """(Ė, z): velocity error and the critic input."""
        edot = list(map(sub, measurement.velocity, reference.velocity))
        return edot, list(map(add, edot, map(mul, self._lam, map(sub, measurement.position, reference.position))))

    def compensation_terms(self, measurement: Measurement, reference: Reference,
                           edot: list[float]) -> tuple[list[float], list[float]]:
        """(u1, u2), u1 with the filtered input's reference acceleration."""
        # u1 + (−λ Ė) / g (and − (1 − β) τ_s / γ), element by element
        u1 = list(map(add, self.compensation.u1(measurement, reference),
                      map(truediv, map(mul, self._neg_lam, edot), self._gains)))
        if self._jtf_removed is not None:
            u1 = list(map(sub, u1, map(mul, self._jtf_removed, measurement.joint_torque)))
        return u1, self.compensation.u2(reference)

    def update_design_model(self, measurement: Measurement) -> None:
        """A configuration-dependent coupled design model follows the measured position."""
        if self.design is not None and self.design.links is not None:
            self._b = self.design.input_matrix_rows(measurement.position)
            self.game.b = np.array(self._b).reshape(self.game.b.shape)

    def policy_at(self, z: np.ndarray):
        """(∇σ(z), the critics' gradients (critics, n), û3, ψ̂) at critic input z, as numpy arrays
        (analysis; the cycle computes the same in its generated function)."""
        z = np.asarray(z, dtype=float)
        jac = self.basis.jacobian(z)
        gradients = self.weights @ jac
        u3, psi = self.game.policy(gradients)
        return jac, gradients, u3, psi

    def step(self, t: float, measurement: Measurement, reference: Reference) -> ControlOutput:
        if self._follows_position:
            self.update_design_model(measurement)
        torque, u1, u2, u3, z, residual = self._critic_cycle(measurement, reference, self.dt)
        return OUTPUT(torque, {
            "u1": u1, "u2": u2, "u3": u3, "critic_input": z,
            "critic_weights": self._weights, "hamiltonian_residual": residual})

    def _critic_cycle(self, measurement: Measurement, reference: Reference, step: float):
        """One cycle of the law in its generated function (mus_hil.control.critic_kernel): the
        torque, u1, u2, û3, z and e_J, after one gradient step on E_J = ½ e_J² per critic
        (paper 35) over `step`. The weight list is replaced, never changed: a cycle's internals
        keep that cycle's weights."""
        compensation = self.compensation
        u2 = compensation.u2(reference)
        torque, u1, u3, z, residual, weights, norm_sq, zdot = self._cycle(
            measurement.position, measurement.velocity, reference.position, reference.velocity,
            measurement.joint_torque, compensation.u1(measurement, reference), u2, self._weights, self._b,
            self._z_prev, self._zdot_filtered, step)
        if zdot is not None:
            self._z_prev, self._zdot_filtered = z, zdot
        if norm_sq is not None:
            self._weights = weights
            self._check_weights(math.sqrt(norm_sq))
        return torque, u1, u2, u3, z, residual

    def _check_weights(self, norm: float) -> None:
        limit = self.settings.max_weight_norm
        if not math.isfinite(norm) or norm > limit:
            raise CriticDiverged(
                f"{self.name} critic weights diverged: |W| = {norm:.3g} exceeds max_weight_norm "
                f"{limit:g} (learning rate {self.rate:g}); stopped before the torque follows")
