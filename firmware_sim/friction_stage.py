r"""One implicit stage of the plant's integrator: the joint velocities V that solve

    M (V − w) = β (b − Γ F(q_c + β V, V)),

M the (frozen) joint-space mass matrix, b the (frozen) non-friction generalised forces, Γ the
gear ratios, F the regularised joint friction of :mod:`mus_hil.physics.friction`, β = γh of the
SDIRK scheme and w, q_c what the earlier stages contribute. The friction is taken fully
implicitly (the tanh sign is what makes the plant stiff), by Newton's method on the residual
G(V) with the Jacobian M + β Γ diag(max(0, ∂F/∂V)) and a halving line search on |G|²: a plain
Newton step can jump from one saturated side of the tanh to the other and cycle there.

Everything is Python floats: for a handful of joints that is far cheaper than numpy.
"""

from __future__ import annotations

import math

# A stage is solved once a Newton update moves no velocity by more than this fraction of the
# tanh's sign velocity ε (the update is applied). Newton converges quadratically here with a
# curvature of at most ~1/ε, so what is left is ≲ (1e-3 ε)² / ε = 1e-6 ε (1e-9 rad/s at ε = 1e-3).
NEWTON_TOLERANCE = 1e-3
MAX_EVALUATIONS = 100   # residual evaluations per stage: bounds a stage on bad input (NaN never converges)
MAX_HALVINGS = 12       # line-search bound (a step of 2^-12 of Newton's)

FrictionTuple = tuple[float, float, float, float, float, float]   # f_b, f_c, f_s, f_tau, A, w


def solve_spd(a: list[list[float]], b: list[float]) -> list[float]:
    """Solve a small SPD system in pure Python (Gaussian elimination, no pivoting)."""
    m = len(b)
    if m == 1:
        return [b[0] / a[0][0]]
    if m == 2:
        (a00, a01), (a10, a11) = a
        det = a00 * a11 - a01 * a10
        return [(a11 * b[0] - a01 * b[1]) / det, (a00 * b[1] - a10 * b[0]) / det]
    a = [row[:] for row in a]
    b = b[:]
    for c in range(m):
        piv = a[c][c]
        for r in range(c + 1, m):
            f = a[r][c] / piv
            if f:
                row_r, row_c = a[r], a[c]
                for j in range(c, m):
                    row_r[j] -= f * row_c[j]
                b[r] -= f * b[c]
    x = [0.0] * m
    for r in range(m - 1, -1, -1):
        s = b[r] - sum(a[r][j] * x[j] for j in range(r + 1, m))
        x[r] = s / a[r][r]
    return x


def _residual(mat: list[list[float]], bb: list[float], w: list[float], qc: list[float], beta: float,
              bg: list[float], fric: list[FrictionTuple], inv_eps: float,
              v: list[float]) -> tuple[list[float], list[float], float]:
    """G(V), β Γ max(0, ∂F/∂V) per joint, and |G|² (bb = β b, bg = β Γ)."""
    m = len(v)
    g = [0.0] * m
    slopes = [0.0] * m
    norm = 0.0
    for i in range(m):
        fb, fc, fs, ft, pa, pw = fric[i]
        vi = v[i]
        s = math.tanh(vi * inv_eps)
        e = fs * math.exp(-ft * vi * vi)
        c = fc + e + pa * math.sin(pw * (qc[i] + beta * vi))
        d = fb + c * (1.0 - s * s) * inv_eps - 2.0 * ft * vi * e * s
        slopes[i] = bg[i] * d if d > 0.0 else 0.0
        row = mat[i]
        r = bg[i] * (fb * vi + c * s) - bb[i]
        for j in range(m):
            r += row[j] * (v[j] - w[j])
        g[i] = r
        norm += r * r
    return g, slopes, norm


def solve_stage(mat: list[list[float]], b: list[float], w: list[float], qc: list[float], beta: float,
                gam: list[float], fric: list[FrictionTuple], inv_eps: float,
                guess: list[float]) -> list[float]:
    """V of the stage equation (module docstring), any number of joints; `guess` starts Newton.

    Each pass evaluates the residual at a trial point: the first, a full Newton step from the
    last accepted point, or (when |G|² did not drop) half the previous trial step.
    """
    m = len(guess)
    if m == 0:
        return []
    tol = NEWTON_TOLERANCE / inv_eps
    bb = [beta * x for x in b]
    bg = [beta * x for x in gam]
    base = guess[:]
    step = [0.0] * m
    t = 0.0
    norm = math.inf
    halvings = 0
    for _ in range(MAX_EVALUATIONS):
        trial = [base[i] + t * step[i] for i in range(m)]
        g, slopes, norm_t = _residual(mat, bb, w, qc, beta, bg, fric, inv_eps, trial)
        if norm_t < norm or halvings == MAX_HALVINGS:
            base, norm, halvings, t = trial, norm_t, 0, 1.0
            jac = [row[:] for row in mat]
            for i in range(m):
                jac[i][i] += slopes[i]
            step = solve_spd(jac, [-x for x in g])
            if max(abs(x) for x in step) <= tol:
                return [base[i] + step[i] for i in range(m)]
        else:
            t *= 0.5
            halvings += 1
    return base


def solve_stage_2(m00: float, m01: float, m10: float, m11: float, b0: float, b1: float,
                  w0: float, w1: float, qc0: float, qc1: float, beta: float, g0: float, g1: float,
                  f0: FrictionTuple, f1: FrictionTuple, inv_eps: float,
                  v0: float, v1: float) -> tuple[float, float]:
    """:func:`solve_stage` for two joints, unrolled: the same floating-point operations."""
    fb0, fc0, fs0, ft0, pa0, pw0 = f0
    fb1, fc1, fs1, ft1, pa1, pw1 = f1
    tanh, exp, sin = math.tanh, math.exp, math.sin
    tol = NEWTON_TOLERANCE / inv_eps
    bb0, bb1, bg0, bg1 = beta * b0, beta * b1, beta * g0, beta * g1
    x0 = x1 = t = 0.0
    norm = math.inf
    halvings = 0
    for _ in range(MAX_EVALUATIONS):
        u0 = v0 + t * x0
        u1 = v1 + t * x1
        s0 = tanh(u0 * inv_eps)
        s1 = tanh(u1 * inv_eps)
        e0 = fs0 * exp(-ft0 * u0 * u0)
        e1 = fs1 * exp(-ft1 * u1 * u1)
        c0 = fc0 + e0 + pa0 * sin(pw0 * (qc0 + beta * u0))
        c1 = fc1 + e1 + pa1 * sin(pw1 * (qc1 + beta * u1))
        r0 = bg0 * (fb0 * u0 + c0 * s0) - bb0 + m00 * (u0 - w0) + m01 * (u1 - w1)
        r1 = bg1 * (fb1 * u1 + c1 * s1) - bb1 + m10 * (u0 - w0) + m11 * (u1 - w1)
        norm_t = 0.0 + r0 * r0 + r1 * r1
        if norm_t < norm or halvings == MAX_HALVINGS:
            v0, v1, norm, halvings, t = u0, u1, norm_t, 0, 1.0
            d0 = fb0 + c0 * (1.0 - s0 * s0) * inv_eps - 2.0 * ft0 * u0 * e0 * s0
            d1 = fb1 + c1 * (1.0 - s1 * s1) * inv_eps - 2.0 * ft1 * u1 * e1 * s1
            a00 = m00 + bg0 * d0 if d0 > 0.0 else m00
            a11 = m11 + bg1 * d1 if d1 > 0.0 else m11
            det = a00 * a11 - m01 * m10
            x0 = (a11 * -r0 - m01 * -r1) / det
            x1 = (a00 * -r1 - m10 * -r0) / det
            if max(abs(x0), abs(x1)) <= tol:
                return v0 + x0, v1 + x1
        else:
            t *= 0.5
            halvings += 1
    return v0, v1


def sdirk_stages_2(m00: float, m01: float, m10: float, m11: float, c0: float, c1: float,
                   q0: float, q1: float, v0: float, v1: float, a0: float, a1: float, beta: float, rest: float,
                   g0: float, g1: float, f0: FrictionTuple, f1: FrictionTuple,
                   inv_eps: float) -> tuple[float, float, float, float, float, float]:
    """Both implicit stages of one step for two joints, given the step's link terms (M and the forces
    c): (q0, q1, v0, v1, a0, a1) after the step. One call per step, so that compiled it crosses
    into machine code once (firmware_sim.compiled_stage)."""
    s0, s1 = solve_stage_2(m00, m01, m10, m11, c0, c1, v0, v1, q0, q1, beta, g0, g1, f0, f1,
                           inv_eps, v0 + beta * a0, v1 + beta * a1)
    a0 = (s0 - v0) / beta
    a1 = (s1 - v1) / beta
    w0 = v0 + rest * a0
    w1 = v1 + rest * a1
    q0 += rest * s0
    q1 += rest * s1
    v0, v1 = solve_stage_2(m00, m01, m10, m11, c0, c1, w0, w1, q0, q1, beta, g0, g1, f0, f1,
                           inv_eps, w0 + beta * a0, w1 + beta * a1)
    a0 = (v0 - w0) / beta
    a1 = (v1 - w1) / beta
    q0 += beta * v0
    q1 += beta * v1
    return q0, q1, v0, v1, a0, a1
