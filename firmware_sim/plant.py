r"""Pure plant model of a modular arm: rotors + reducers + friction + links (no bus, no clock).

Model (energy-consistent form of the paper's eq. 1/3/5)
-------------------------------------------------------
Joint angles θ (n), motor torques τ (motor side, control input), reducer ratios γ_i, rotor
inertias I_m,i about their spin axes. Rotor i sits on link i−1 and spins about a_m,i; its
absolute axial spin is

    ω_i = γ_i θ̇_i + Σ_{k<i} Λ_ki θ̇_k = a_iᵀ θ̇,   Λ_ki = a_m,iᵀ a_l,k,
    a_i[i] = γ_i,  a_i[k] = Λ_ki (k < i),  a_i[k] = 0 (k > i).

Only axial spin is kept, so the rotor kinetic energy is ½ Σ I_m,i (a_iᵀθ̇)² with constant
a_i. The Ω_mki = a_m,iᵀ(a_l,m × a_l,k) gyroscopic terms come from the carrier's rotation
perpendicular to the spin axis; they vanish for planar / parallel-axis chains (the default
rig). :func:`coupling_matrices` returns them, the dynamics use Λ only.

Lagrangian L = ½ θ̇ᵀ M_L θ̇ + ½ Σ I_m,i ω_i² − V(θ). The motor torque τ_i and the motor-side
friction F_i act between rotor i and its stator (link i−1), i.e. on the relative spin γ_i θ̇_i,
so their generalised force on joint i is γ_i (τ_i − F_i). Hence

    M_tot(θ) θ̈ = γ∘(τ − F) + τ_ext − h(θ, θ̇),     M_tot = M_L + Σ_i I_m,i a_i a_iᵀ,

which splits exactly into the paper's rotor equation (eq. 1, with I_dc = I_m,i Σ Λ_ki θ̈_k)

    I_m,i ω̇_i + F_i(θ_i, θ̇_i) + τ_s,i / γ_i = τ_i
    ⇒  τ_s,i = γ_i (τ_i − F_i) − γ_i I_m,i ω̇_i                      (torque-sensor reading)

and the link side, where the sensor of joint k carries everything distal including the
reaction of the downstream rotors:

    (M_L θ̈ + h)_k + Σ_{i>k} I_m,i Λ_ki ω̇_i = τ_s,k + τ_ext,k.

Friction (motor side, function of the *joint* velocity, paper eq. 3):

    F = f_b θ̇ + (f_c + f_s exp(−f_τ θ̇²) + A sin(w θ)) · sgn(θ̇).

Treatment of sgn() at zero velocity
-----------------------------------
sgn(θ̇) is smoothed to tanh(θ̇ / sign_velocity) (default 1e-3 rad/s). A stuck joint under a
torque below breakaway therefore creeps at |θ̇| ≲ sign_velocity·atanh(τ/(f_c+f_s)) instead of
stopping exactly; above breakaway there is no equilibrium and it slips. The smoothed law is
very stiff near 0 (slope γ f_c / sign_velocity on the joint), so it is integrated
implicitly, see below.

Integration
-----------
Each :meth:`Plant.step` holds τ (zero-order hold) over ``duration`` split into ``substeps``
fixed steps h (one per 1 ms cycle by default, see ``plant_builder.PLANT_STEP_S``). A step is
the two-stage, L-stable, stiffly accurate SDIRK scheme (Alexander; γ = 1 − 1/√2), second order:

    V1 = θ̇ + γh a(Θ1, V1),                         Θ1 = θ + γh V1
    V2 = θ̇ + (1 − γ)h a(Θ1, V1) + γh a(Θ2, V2),     Θ2 = θ + (1 − γ)h V1 + γh V2
    θ ← Θ2,  θ̇ ← V2,

with M_tot a = γ∘(τ − F) + τ_ext − h. The friction F is implicit in every stage, solved by
Newton's method with a line search (:mod:`firmware_sim.friction_stage`): the stiff tanh
is what needs it, and L-stability makes a stuck joint settle at once instead of ringing. The
link terms M_L and h are smooth and slow against a step; they are evaluated once per step, at
the explicit midpoint (θ + h/2·θ̇, θ̇ + h/2·θ̈_prev), θ̈_prev the previous step's last-stage
acceleration, and held over it: one pinocchio evaluation per step, still second order (the
Coriolis terms need the midpoint speed: with θ̇ alone the frictionless energy drifts first
order). The link-side sensor torque of the step uses the last stage's acceleration and those
link terms, so it equals γ∘(τ − F) − γ∘I_m ω̇ with the friction the stage applied. Accuracy
against an exact integration of the same model: docs/performance.md ("Plant integrator") and
tests/test_plant_integrator.py.

Brakes: ``locked[i]`` holds joint i (ideal brake): its velocity is set to zero and its
acceleration is zero; the reduced system is solved for the free joints and τ_s,i of a
locked joint comes from the link-side equation.

The hot path works on Python floats: for 2 joints that is far cheaper than numpy on
length-2 arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from firmware_sim.compiled_stage import two_joint_stages
from firmware_sim.friction_stage import solve_stage
from mus_hil.physics.friction import DEFAULT_SIGN_VELOCITY
from mus_hil.physics.links import LinkDynamics
from mus_hil.physics.modules import ModuleTruth, coupling_matrices, rotor_mass_matrix, rotor_spin_matrix

__all__ = ["PlantParams", "Plant"]


@dataclass(frozen=True)
class PlantParams:
    modules: tuple[ModuleTruth, ...]
    substeps: int = 1  # integration steps per Plant.step call (per control cycle)
    sign_velocity: float = DEFAULT_SIGN_VELOCITY  # rad/s, tanh smoothing of sgn()


GAMMA = 1.0 - math.sqrt(0.5)   # SDIRK's γ: L-stable, second order


def _floats(x: Sequence[float] | np.ndarray, n: int, what: str) -> list[float]:
    out = x.tolist() if isinstance(x, np.ndarray) else [float(e) for e in x]
    if len(out) != n:
        raise ValueError(f"{what} has {len(out)} entries, plant has {n} joints")
    return out


class Plant:
    """Fixed-step simulation of the arm; see the module docstring for the model."""

    _fast_path = True  # unrolled 2-joint loop (tests switch it off to compare)

    def __init__(
        self,
        params: PlantParams,
        links: LinkDynamics,
        q0: Sequence[float] | np.ndarray | None = None,
        v0: Sequence[float] | np.ndarray | None = None,
    ) -> None:
        n = len(params.modules)
        if links.n != n:
            raise ValueError(f"links have {links.n} joints, params have {n} modules")
        if params.substeps < 1:
            raise ValueError("substeps must be >= 1")
        self.params = params
        self.links = links
        self.n = n
        self.time = 0.0
        mods = params.modules
        self._gamma = [float(m.gear_ratio) for m in mods]
        self._im = [float(m.rotor_inertia) for m in mods]
        self._fric = [m.friction for m in mods]
        self._fric_tuples = [
            (   # floats: the compiled stage solver is built for float tuples
                float(f.viscous),
                float(f.coulomb),
                float(f.stribeck),
                float(f.stribeck_shape),
                float(f.position_amplitude),
                float(f.position_frequency),
            )
            for f in self._fric
        ]
        self._eps = float(params.sign_velocity)
        self._substeps = int(params.substeps)
        self._stages_2 = two_joint_stages()
        lam, _ = coupling_matrices(mods)
        self._lam = lam.tolist()
        a = rotor_spin_matrix(mods, lam)  # a_i rows: ω = A θ̇
        self._a = a.tolist()
        self._mrot = rotor_mass_matrix(mods, a).tolist()
        self._q = [0.0] * n if q0 is None else _floats(q0, n, "q0")
        self._v = [0.0] * n if v0 is None else _floats(v0, n, "v0")
        self._qa = np.array(self._q, dtype=float)
        self._va = np.array(self._v, dtype=float)
        self._zeros = [0.0] * n
        self._all = list(range(n))
        self._tau_s = [0.0] * n
        self._acc = [0.0] * n

    # -- state -------------------------------------------------------------------------
    @property
    def q(self) -> np.ndarray:
        """Joint angles θ, rad (copy)."""
        return np.array(self._q)

    @property
    def v(self) -> np.ndarray:
        """Joint velocities θ̇, rad/s (copy)."""
        return np.array(self._v)

    def readings(self) -> tuple[list[float], list[float], list[float]]:
        """(θ, θ̇, τ_s) as lists of floats (copies): the same numbers as `q`, `v` and
        `joint_torque()`, without building arrays (the firmware samples them every cycle)."""
        return self._q[:], self._v[:], self._tau_s[:]

    def rotor_velocity(self) -> np.ndarray:
        """Absolute rotor spins ω = A θ̇, rad/s."""
        return np.array(self._a) @ np.array(self._v)

    def joint_torque(self) -> np.ndarray:
        """Link-side τ_s per joint (noise-free torque-sensor reading) of the last substep."""
        return np.array(self._tau_s)

    def energy(self) -> float:
        """Link KE + rotor KE + gravitational potential, J."""
        v = np.array(self._v)
        m = self.links.mass_matrix(np.array(self._q))
        w = np.array(self._a) @ v
        return float(
            0.5 * v @ m @ v + 0.5 * np.dot(self._im, w * w) + self.links.potential(np.array(self._q))
        )

    # -- integration -------------------------------------------------------------------
    def step(
        self,
        motor_torque: Sequence[float] | np.ndarray,
        duration: float,
        external_torque: Sequence[float] | np.ndarray | None = None,
        locked: Sequence[bool] | np.ndarray | None = None,
    ) -> None:
        """Advance by ``duration`` s holding ``motor_torque`` (motor side, N·m) constant.

        ``external_torque`` (joint side, N·m) acts on the links; ``locked[i]`` engages the
        holding brake of joint i for the whole interval.
        """
        n = self.n
        tau = _floats(motor_torque, n, "motor_torque")
        text = (
            self._zeros
            if external_torque is None
            else _floats(external_torque, n, "external_torque")
        )
        v = self._v
        if locked is None or not any(locked):
            free = self._all
        else:
            free = [i for i in range(n) if not locked[i]]
            for i in range(n):
                if locked[i]:
                    v[i] = 0.0
        ns = self._substeps
        h = duration / ns
        if n == 2 and free is self._all and self._fast_path:
            self._steps_2(tau, text, h, ns)
        else:
            self._steps(tau, text, h, ns, free)
        self.time += duration

    def _steps(self, tau: list[float], text: list[float], h: float, ns: int, free: list[int]) -> None:
        """`ns` SDIRK steps of `h` (module docstring), any number of joints, locked ones held."""
        q, v, qa, va, n = self._q, self._v, self._qa, self._va, self.n
        gam, mrot = self._gamma, self._mrot
        g_free = [gam[i] for i in free]
        f_free = [self._fric_tuples[i] for i in free]
        inv_eps = 1.0 / self._eps
        beta = GAMMA * h
        rest = h - beta
        half = 0.5 * h
        acc = [self._acc[i] if i in free else 0.0 for i in range(n)]   # the previous step's: Newton's start
        ml: list[list[float]] = mrot
        hl: list[float] = self._zeros
        for _ in range(ns):
            for i in range(n):
                qa[i] = q[i] + half * v[i]
                va[i] = v[i] + half * acc[i]
            ml, hl = self.links.mass_and_bias(qa, va)
            mat = [[ml[i][j] + mrot[i][j] for j in free] for i in free]
            b = [gam[i] * tau[i] + text[i] - hl[i] for i in free]
            v0 = [v[i] for i in free]
            q0 = [q[i] for i in free]
            guess = [v0[r] + beta * acc[i] for r, i in enumerate(free)]
            v1 = solve_stage(mat, b, v0, q0, beta, g_free, f_free, inv_eps, guess)
            a1 = [(v1[r] - v0[r]) / beta for r in range(len(free))]
            w = [v0[r] + rest * a1[r] for r in range(len(free))]
            qc = [q0[r] + rest * v1[r] for r in range(len(free))]
            guess = [w[r] + beta * a1[r] for r in range(len(free))]
            v2 = solve_stage(mat, b, w, qc, beta, g_free, f_free, inv_eps, guess)
            for r, i in enumerate(free):
                acc[i] = (v2[r] - w[r]) / beta
                v[i] = v2[r]
                q[i] = qc[r] + beta * v2[r]
        self._acc = acc
        self._tau_s = self._sensor_torque(ml, hl, acc, text)

    def _steps_2(self, tau: list[float], text: list[float], h: float, ns: int) -> None:
        """Hot path: 2 free joints, the same maths (same float operations) as :meth:`_steps`, unrolled."""
        q, v, qa, va = self._q, self._v, self._qa, self._va
        terms = self.links.mass_and_bias
        (r00, r01), (r10, r11) = self._mrot
        g0, g1 = self._gamma
        f0, f1 = self._fric_tuples
        stages = self._stages_2
        inv_eps = 1.0 / self._eps
        beta = GAMMA * h
        rest = h - beta
        half = 0.5 * h
        b0 = g0 * tau[0] + text[0]
        b1 = g1 * tau[1] + text[1]
        q0, q1 = q
        v0, v1 = v
        a0, a1 = self._acc
        ml, hl = self._mrot, self._zeros
        for _ in range(ns):
            qa[0] = q0 + half * v0
            qa[1] = q1 + half * v1
            va[0] = v0 + half * a0
            va[1] = v1 + half * a1
            ml, hl = terms(qa, va)
            (l00, l01), (l10, l11) = ml
            h0, h1 = hl
            m00, m01, m10, m11 = l00 + r00, l01 + r01, l10 + r10, l11 + r11
            q0, q1, v0, v1, a0, a1 = stages(m00, m01, m10, m11, b0 - h0, b1 - h1, q0, q1, v0, v1, a0, a1,
                                            beta, rest, g0, g1, f0, f1, inv_eps)
        q[0], q[1], v[0], v[1] = q0, q1, v0, v1
        self._acc = [a0, a1]
        # _sensor_torque for two joints, written out
        (w00, _), (w10, w11) = self._a
        wdot1 = w10 * a0 + w11 * a1
        (l00, l01), (l10, l11) = ml
        self._tau_s = [l00 * a0 + l01 * a1 + hl[0] + self._im[1] * self._lam[0][1] * wdot1 - text[0],
                       l10 * a0 + l11 * a1 + hl[1] - text[1]]

    def _sensor_torque(
        self,
        ml: list[list[float]],
        hl: list[float],
        acc: list[float],
        text: list[float],
    ) -> list[float]:
        """Link-side τ_s: (M_L θ̈ + h)_k + Σ_{i>k} I_m,i Λ_ki ω̇_i − τ_ext,k, with the link terms and
        the acceleration of the last step (for a free joint the same as γ(τ − F − I_m ω̇) with the
        friction its stage applied; a locked joint's θ̈ is 0)."""
        n, im, lam, a = self.n, self._im, self._lam, self._a
        wdot = [0.0] * n
        for i in range(n):
            row = a[i]
            x = 0.0
            for k in range(i + 1):
                x += row[k] * acc[k]
            wdot[i] = x
        out = [0.0] * n
        for k in range(n):
            row = ml[k]
            x = 0.0
            for j in range(n):
                x += row[j] * acc[j]
            x += hl[k]
            for i in range(k + 1, n):
                x += im[i] * lam[k][i] * wdot[i]
            out[k] = x - text[k]
        return out
