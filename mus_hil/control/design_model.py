"""The critic's design model with the arm's inertial coupling (critic setting design_model = "coupled").

With u1 feeding back β times the measured joint torque (β = `jtf_weight`, 1 = full joint torque
feedback), the motor-side error dynamics the critic sees are

    M̂(q) ż = Γ u3,   M̂(q) = Âᵀ diag(Î_m) Â + (1 − β) M̂_L(q),   so ż = B̂(q) u3, B̂ = M̂⁻¹ Γ

Â is the rotor-to-joint map (γ̂_i on the diagonal, the axis coupling Λ̂_ki below it), M̂_L the
link mass matrix from the rig's URDF (needed only when β < 1, through pinocchio, the sim extra).
With β = 1 the link inertia is cancelled by the measured torque and only the small rotor
coupling remains; the decoupled default is B̂ = diag(g), g_i = 1/(Î_m,i γ̂_i).
"""

from __future__ import annotations

import numpy as np

from mus_hil.errors import ConfigError
from mus_hil.physics.links import load_links
from mus_hil.physics.modules import rotor_mass_matrix
from mus_hil.rig import NominalModule, RigConfig


def rotor_mass(modules: tuple[NominalModule, ...]) -> np.ndarray:
    """Âᵀ diag(Î_m) Â: the rotors' kinetic energy in joint coordinates (nominal γ̂ and Λ̂)."""
    a = np.diag([m.gear_ratio for m in modules])
    for i, m in enumerate(modules):
        a[i, :i] = m.coupling[:i]
    return rotor_mass_matrix(modules, spin=a)


def _link_model(rig: RigConfig):
    """M̂_L(q) from the rig's URDF (mus_hil.physics, pinocchio)."""
    try:
        return load_links(rig.links_urdf, rig.gravity)
    except ModuleNotFoundError:
        raise ConfigError("design_model = \"coupled\" with jtf_weight < 1 needs the link model: "
                          "pinocchio (pip install 'mus-hil[sim]')") from None


class CoupledDesignModel:
    """B̂(q) = M̂(q)⁻¹ Γ for the critic's Hamiltonian and policy."""

    def __init__(self, rig: RigConfig, jtf_weight: float) -> None:
        modules = tuple(m.nominal for m in rig.modules)
        self.gear = np.array([m.gear_ratio for m in modules])
        self.rotors = rotor_mass(modules)
        self.link_weight = 1.0 - jtf_weight
        self.links = None
        if self.link_weight > 0.0:
            if rig.links_urdf is None:
                raise ConfigError(f"{rig.path}: design_model = \"coupled\" with jtf_weight < 1 needs "
                                  "rig.links_urdf (the link model)")
            self.links = _link_model(rig)
        self._constant = None if self.links is not None else self._solve(self.rotors)
        self._rotor_rows = self.rotors.tolist()
        self._gear_list = self.gear.tolist()

    def _solve(self, mass: np.ndarray) -> np.ndarray:
        return np.linalg.solve(mass, np.diag(self.gear))

    def mass(self, q: np.ndarray) -> np.ndarray:
        if self.links is None:
            return self.rotors
        return self.rotors + self.link_weight * self.links.mass_matrix(q)

    def input_matrix(self, q) -> np.ndarray:
        """B̂(q), (n, n): ż = B̂ u3."""
        if self._constant is not None:
            return self._constant
        return self._solve(self.mass(np.asarray(q, dtype=float)))

    def input_matrix_rows(self, q) -> list[float]:
        """B̂(q) row-major in plain floats: the cycle's path (numpy on a 2 × 2 costs more than the
        arithmetic); the same matrix as input_matrix to rounding."""
        if self._constant is not None:
            return self._constant.ravel().tolist()
        m = self.links.mass_rows(q)
        w = self.link_weight
        mass = [[r + w * v for r, v in zip(rotor_row, row)] for rotor_row, row in zip(self._rotor_rows, m)]
        return solve_diagonal_rhs(mass, self._gear_list)

    def coupling(self, q) -> float:
        """κ = |M̂_12| / √(M̂_11 M̂_22) for two joints (the largest pair for more)."""
        m = self.mass(np.asarray(q, dtype=float))
        d = np.sqrt(np.diag(m))
        k = np.abs(m / np.outer(d, d))
        np.fill_diagonal(k, 0.0)
        return float(k.max())


def solve_diagonal_rhs(mass: list[list[float]], diagonal: list[float]) -> list[float]:
    """X = M⁻¹ diag(d), row-major: in closed form for two joints (a numpy call on a 2 × 2 costs ten
    times the arithmetic), by LAPACK for more."""
    if len(diagonal) == 2:
        (a, b), (c, d) = mass
        inv = 1.0 / (a * d - b * c)
        g0, g1 = diagonal
        return [d * inv * g0, -b * inv * g1, -c * inv * g0, a * inv * g1]
    return np.linalg.solve(np.array(mass), np.diag(diagonal)).ravel().tolist()
