"""Offline policy iteration (paper §3.3) on the nominal error model: the critic's starting weights.

Start from an admissible policy u⁽⁰⁾ = −K0 z (ψ⁽⁰⁾ = 0). Step 2, policy evaluation: for every
critic k find Ŵ_k with  utility_k(z, u⁽ʲ⁾, ψ⁽ʲ⁾) + ∇V̂_kᵀ ż(u⁽ʲ⁾, ψ⁽ʲ⁾) = 0  on a grid of error
states (linear least squares in Ŵ_k). Step 3, improvement: the game's policy from the new
critics. Step 4: stop when ‖Ŵ⁽ʲ⁺¹⁾ − Ŵ⁽ʲ⁾‖ <= tol ‖Ŵ⁽ʲ⁺¹⁾‖. The same routine serves the
cooperative game (one critic) and the non-zero-sum game (one per module: a Nash iteration).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from mus_hil.control.critic import GaussianBasis


@dataclass
class PolicyIterationResult:
    weights: np.ndarray                 # (critics, units)
    iterations: int
    converged: bool
    history: list[np.ndarray] = field(default_factory=list)


def sample_states(n: int, radius: float, per_axis: int, max_points: int = 4096) -> np.ndarray:
    """A regular grid over |z_i| <= radius, or seeded uniform samples when the grid is too big."""
    if per_axis ** n <= max_points:
        axis = np.linspace(-radius, radius, per_axis)
        return np.array(list(itertools.product(axis, repeat=n)))
    return np.random.default_rng(0).uniform(-radius, radius, size=(max_points, n))


def policy_iteration(game, basis: GaussianBasis, samples: np.ndarray, initial_gain: float,
                     iterations: int, tolerance: float) -> PolicyIterationResult:
    jacobians = np.array([basis.jacobian(z) for z in samples])         # (N, m, n)
    policy = [(-initial_gain * z, np.zeros_like(z)) for z in samples]
    weights = np.zeros((game.critics, basis.units))
    history = []
    for iteration in range(1, iterations + 1):
        rows = np.empty((len(samples), basis.units))
        targets = np.empty((len(samples), game.critics))
        for s, (z, (u, psi)) in enumerate(zip(samples, policy)):
            rows[s] = jacobians[s] @ game.model_zdot(u, psi)
            targets[s] = -game.utilities(z, u, psi)
        new = np.linalg.lstsq(rows, targets, rcond=None)[0].T              # (critics, m)
        history.append(new)
        change = np.linalg.norm(new - weights)
        weights = new
        policy = [game.policy(weights @ jacobians[s]) for s in range(len(samples))]
        if change <= tolerance * np.linalg.norm(new):
            return PolicyIterationResult(weights, iteration, True, history)
    return PolicyIterationResult(weights, iterations, False, history)
