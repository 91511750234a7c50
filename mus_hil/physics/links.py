"""Link-side rigid-body dynamics of the arm (no rotors, no friction).

Everything the plant needs from the links sits behind :class:`LinkDynamics`:
``M_L(q)``, ``h(q, v)`` (Coriolis + centrifugal + gravity) and the potential ``V(q)``
(for energy checks). :class:`PinocchioLinks` builds any modular chain from a URDF;
:class:`PlanarTwoLink` is the closed-form planar 2-link used as an independent check.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from mus_hil.errors import ConfigError

__all__ = ["LinkDynamics", "PinocchioLinks", "PlanarTwoLink", "PinocchioMissingError", "load_links"]


@runtime_checkable
class LinkDynamics(Protocol):
    """Link-side dynamics ``M_L(q) q̈ + h(q, v) = τ`` of an ``n``-joint chain."""

    n: int

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Symmetric joint-space mass matrix ``M_L(q)``, shape (n, n)."""
        ...

    def bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``h(q, v)``: Coriolis + centrifugal + gravity torques, shape (n,)."""
        ...

    def mass_rows(self, q) -> list[list[float]]:
        """``M_L(q)`` as Python lists (a configuration-dependent design model's hot path)."""
        ...

    def potential(self, q: np.ndarray) -> float:
        """Gravitational potential energy ``V(q)`` in J (zero reference: base frame origin)."""
        ...

    def mass_and_bias(self, q: np.ndarray, v: np.ndarray) -> tuple[list[list[float]], list[float]]:
        """``M_L(q)`` and ``h(q, v)`` as Python lists, the same numbers (the plant's hot path)."""
        ...


class PinocchioMissingError(ModuleNotFoundError):
    """Raised when URDF link dynamics are requested without pinocchio installed."""


_PIN_MESSAGE = "pinocchio (pip install 'mus-hil[sim]') is needed for URDF link dynamics"


def _import_pinocchio() -> Any:
    try:
        import pinocchio
    except ModuleNotFoundError as exc:
        raise PinocchioMissingError(_PIN_MESSAGE, name="pinocchio") from exc
    return pinocchio


class PinocchioLinks:
    """URDF chain through pinocchio (``crba`` / ``nonLinearEffects`` / potential energy)."""

    def __init__(self, model: Any) -> None:
        self._pin = _import_pinocchio()
        if model.nq != model.nv:
            raise ValueError("only chains with nq == nv (revolute/prismatic joints) are supported")
        self.model = model
        self.data = model.createData()
        self.n: int = int(model.nv)
        self.joint_names: tuple[str, ...] = tuple(model.names[1:])
        # crba fills only the upper triangle; these are the lower entries to mirror.
        self._lower = [(i, j) for i in range(self.n) for j in range(i)]
        self._crba = self._pin.crba
        self._nle = self._pin.nonLinearEffects

    @classmethod
    def from_urdf(
        cls, path: Path | str, gravity: Sequence[float] = (0.0, -9.81, 0.0)
    ) -> PinocchioLinks:
        """Load ``path`` with gravity ``gravity`` (m/s², world frame)."""
        pin = _import_pinocchio()
        model = pin.buildModelFromUrdf(str(path))
        model.gravity.linear = np.asarray(gravity, dtype=float)
        return cls(model)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        m = self._pin.crba(self.model, self.data, q)
        for i, j in self._lower:
            m[i, j] = m[j, i]
        return m

    def bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self._pin.nonLinearEffects(self.model, self.data, q, v)

    def mass_and_bias(self, q: np.ndarray, v: np.ndarray) -> tuple[list[list[float]], list[float]]:
        return self._mass(q), self._nle(self.model, self.data, q, v).tolist()

    def mass_rows(self, q) -> list[list[float]]:
        return self._mass(np.asarray(q, dtype=float))

    def _mass(self, q: np.ndarray) -> list[list[float]]:
        """crba fills the upper triangle only: mirrored into the lower one."""
        m = self._crba(self.model, self.data, q).tolist()
        for i, j in self._lower:
            m[i][j] = m[j][i]
        return m

    def potential(self, q: np.ndarray) -> float:
        return float(self._pin.computePotentialEnergy(self.model, self.data, q))


class PlanarTwoLink:
    """Closed-form planar 2-link: axes z, gravity along −y, ``q = 0`` = links along +x.

    ``com[i]`` is the distance of link i's centre of mass from joint i along the link;
    ``inertias_zz[i]`` is the link's Izz about its centre of mass. ``lengths[1]`` does not
    enter the dynamics (kept for symmetry with the URDF).
    """

    n = 2

    def __init__(
        self,
        masses: Sequence[float],
        lengths: Sequence[float],
        com: Sequence[float],
        inertias_zz: Sequence[float],
        gravity: float = 9.81,
    ) -> None:
        self.m1, self.m2 = (float(x) for x in masses)
        self.l1, self.l2 = (float(x) for x in lengths)
        self.c1, self.c2 = (float(x) for x in com)
        self.i1, self.i2 = (float(x) for x in inertias_zz)
        self.g = float(gravity)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        k = self.m2 * self.l1 * self.c2 * math.cos(q[1])
        m22 = self.i2 + self.m2 * self.c2**2
        m12 = m22 + k
        m11 = self.i1 + self.m1 * self.c1**2 + m22 + self.m2 * self.l1**2 + 2.0 * k
        return np.array([[m11, m12], [m12, m22]])

    def bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        s = self.m2 * self.l1 * self.c2 * math.sin(q[1])
        c1, c12 = math.cos(q[0]), math.cos(q[0] + q[1])
        g2 = self.g * self.m2 * self.c2 * c12
        g1 = self.g * (self.m1 * self.c1 + self.m2 * self.l1) * c1 + g2
        return np.array([-s * (2.0 * v[0] * v[1] + v[1] ** 2) + g1, s * v[0] ** 2 + g2])

    def mass_and_bias(self, q: np.ndarray, v: np.ndarray) -> tuple[list[list[float]], list[float]]:
        return self.mass_matrix(q).tolist(), self.bias(q, v).tolist()

    def mass_rows(self, q) -> list[list[float]]:
        return self.mass_matrix(q).tolist()

    def potential(self, q: np.ndarray) -> float:
        s1, s12 = math.sin(q[0]), math.sin(q[0] + q[1])
        return self.g * ((self.m1 * self.c1 + self.m2 * self.l1) * s1 + self.m2 * self.c2 * s12)


def load_links(urdf: Path, gravity: Sequence[float]) -> PinocchioLinks:
    """The links of a rig from its URDF; a file pinocchio cannot read is a ConfigError (one line).

    Without pinocchio it raises PinocchioMissingError (a ModuleNotFoundError) for the caller to word.
    """
    try:
        return PinocchioLinks.from_urdf(urdf, gravity=gravity)
    except ModuleNotFoundError:
        raise
    except Exception as exc:  # pinocchio raises ValueError/RuntimeError on a bad URDF
        raise ConfigError(f"cannot load links URDF {urdf}: {str(exc).splitlines()[0][:200]}") from None
