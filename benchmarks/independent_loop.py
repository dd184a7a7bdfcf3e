"""The paper's closed loop written for the benchmark alone: the independent speed baseline.

Nothing here calls the project's kernels or their helpers. The physics is computed from the
beam's parameters with scipy (mode wavenumbers by root finding, mass normalisation by
quadrature, exact ZOH by the matrix exponential, the static compliance in closed form), and
the loop is plain scalar arithmetic: the setpoint read from its segment table with a pointer
that only moves forward, the cosine POI and C(t), C'(t), C''(t) by the chain rule, the
resonant LTV feedforward by classical RK4, the PID state space, the exact-ZOH modal update.
Only data is taken from the built system: the setpoint's segment table, the PID's discrete
matrices and the feedforward's settings (advance, omega_s, zeta_s, substeps).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
import scipy.integrate
import scipy.linalg
import scipy.optimize

from blocks import System


class Beam(NamedTuple):
    """Table I of the paper, the values the shipped scenario's plant uses."""

    L: float = 0.6
    A: float = 1e-4
    rho: float = 7.75e3
    E: float = 2e10
    I: float = 1e-4 / 12
    c_d: float = 0.4625

    @property
    def EI(self) -> float:
        return self.E * self.I

    @property
    def rhoA(self) -> float:
        return self.rho * self.A


def wavenumbers(beam: Beam, n: int) -> np.ndarray:
    """beta_i of tan(beta L) + tanh(beta L) = 0, as sin x cosh x + cos x sinh x = 0."""

    def f(x: float) -> float:
        return math.sin(x) * math.cosh(x) + math.cos(x) * math.sinh(x)

    roots = [
        scipy.optimize.brentq(f, (4 * i - 1) * math.pi / 4 - 0.5, (4 * i - 1) * math.pi / 4 + 0.5)
        for i in range(1, n + 1)
    ]
    return np.array(roots) / beam.L


def modal_constants(beam: Beam, n: int) -> tuple[np.ndarray, ...]:
    """(beta, omega, zeta, a, b) with c_i(r) = a_i cosh(beta_i r) + b_i cos(beta_i r)."""
    beta = wavenumbers(beam, n)
    omega = beta**2 * math.sqrt(beam.EI / beam.rhoA)
    zeta = beam.c_d * omega / (2.0 * beam.EI)
    a, b = np.empty(n), np.empty(n)
    for i, bi in enumerate(beta):

        def shape(r: float, bi: float = bi) -> float:
            return math.cosh(bi * r) / math.cosh(bi * beam.L) + math.cos(bi * r) / math.cos(
                bi * beam.L
            )

        norm = (
            beam.rhoA
            * scipy.integrate.quad(
                lambda r: shape(r) ** 2, 0.0, beam.L, epsabs=0, epsrel=1e-13, limit=200
            )[0]
        )
        k = 1.0 / math.sqrt(norm)
        gain = k * k * shape(0.0) / omega[i] ** 2  # phi_i(0) phi_i(r) / omega_i^2
        a[i] = gain / math.cosh(bi * beam.L)
        b[i] = gain / math.cos(bi * beam.L)
    return beta, omega, zeta, a, b


def zoh(A: np.ndarray, B: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH of x' = A x + B u by the exponential of the augmented matrix."""
    n = A.shape[0]
    augmented = np.zeros((n + 1, n + 1))
    augmented[:n, :n], augmented[:n, n] = A, B
    E = scipy.linalg.expm(augmented * Ts)
    return E[:n, :n], E[:n, n]


def compliance_polynomial(beam: Beam) -> np.ndarray:
    """C(r) = (-r^4/(24 L) + r^3/6 - L r^2/4 + L^3/20) / EI, highest power first: the static
    deflection of the guided-free beam under a unit force at r = 0, less its mean."""
    L = beam.L
    return np.array([-1.0 / (24.0 * L), 1.0 / 6.0, -L / 4.0, 0.0, L**3 / 20.0]) / beam.EI


class Constants(NamedTuple):
    """Everything the loop reads, packed once."""

    Ts: float
    times: np.ndarray  # setpoint segment starts
    states: np.ndarray  # [p, v, a, j] at each start
    snaps: np.ndarray
    r0: float
    w: float
    length: float
    beta: np.ndarray
    ca: np.ndarray
    cb: np.ndarray
    phi: np.ndarray  # (n, 4): each mode's 2x2 ZOH matrix, row-major
    gamma: np.ndarray  # (n, 2)
    rigid: np.ndarray  # [phi01, gamma0, gamma1] of the rigid body (phi00 = phi11 = 1, phi10 = 0)
    Ak: np.ndarray
    Bk: np.ndarray
    Ck: np.ndarray
    Dk: float
    poly: np.ndarray  # C(r), highest power first
    mass: float
    omega_s: float
    zeta_s: float
    advance: float
    substeps: int


def constants(system: System, n_modes: int = 5, substeps: int | None = None) -> Constants:
    """The loop's constants: physics from Table I, data from the built paper system."""
    beam = Beam()
    arrays = {path: b.kernel_params(b.rate * system.Ts) for path, b in system.blocks.items()}
    sp, fb, ff, poi = arrays["setpoint"], arrays["fb"], arrays["ff"], arrays["poi"]
    Ts = system.Ts
    beta, omega, zeta, ca, cb = modal_constants(beam, n_modes)
    phi, gamma = np.empty((n_modes, 4)), np.empty((n_modes, 2))
    for i in range(n_modes):
        A = np.array([[0.0, 1.0], [-(omega[i] ** 2), -2.0 * zeta[i] * omega[i]]])
        P, G = zoh(A, np.array([0.0, omega[i] ** 2]), Ts)
        phi[i], gamma[i] = P.ravel(), G
    mass = beam.rhoA * beam.L
    return Constants(
        Ts=Ts,
        times=sp["times"].copy(),
        states=sp["states"].copy(),
        snaps=sp["snaps"].copy(),
        r0=float(poi["poi"][0]),
        w=float(poi["poi"][1]),
        length=beam.L,
        beta=beta,
        ca=ca,
        cb=cb,
        phi=phi,
        gamma=gamma,
        rigid=np.array([Ts, Ts * Ts / (2.0 * mass), Ts / mass]),
        Ak=fb["A"].copy(),
        Bk=fb["B"][:, 0].copy(),
        Ck=fb["C"][0].copy(),
        Dk=float(fb["D"][0, 0]),
        poly=compliance_polynomial(beam),
        mass=mass,
        omega_s=float(ff["omega_s"][0]),
        zeta_s=float(ff["zeta_s"][0]),
        advance=float(ff["advance"][0]),
        substeps=int(ff["substeps"][0]) if substeps is None else substeps,
    )


@numba.njit(inline="always")
def _segment(t: float, times: np.ndarray, k: int) -> int:
    """The segment holding t, searching forward from segment k."""
    while k + 1 < times.shape[0] and times[k + 1] <= t:
        k += 1
    return k


@numba.njit(inline="always")
def _position_and_acceleration(t, times, states, snaps, k):
    """y_d and y_d'' at t >= times[0] in segment k (constant snap from its start state)."""
    if t < times[0]:
        return states[0, 0], states[0, 2]
    tc = min(t, times[-1])
    d = tc - times[k]
    p0, v0, a0, j0, s = states[k, 0], states[k, 1], states[k, 2], states[k, 3], snaps[k]
    p = p0 + d * (v0 + d * (a0 / 2.0 + d * (j0 / 6.0 + d * s / 24.0)))
    a = a0 + d * (j0 + d * s / 2.0)
    return p, a


@numba.njit(inline="always")
def _signals(t, c: Constants, k):
    """y_d'', C, C', C'' at time t, and the segment pointer moved forward to t."""
    k = _segment(t, c.times, k)
    ydd = _position_and_acceleration(t, c.times, c.states, c.snaps, k)[1]
    cw, sw = math.cos(c.w * t), math.sin(c.w * t)
    r, rd, rdd = c.r0 * (1.0 - cw), c.r0 * c.w * sw, c.r0 * c.w * c.w * cw
    q = c.poly
    C = (((q[0] * r + q[1]) * r + q[2]) * r + q[3]) * r + q[4]
    Cr = ((4.0 * q[0] * r + 3.0 * q[1]) * r + 2.0 * q[2]) * r + q[3]
    Crr = (12.0 * q[0] * r + 6.0 * q[1]) * r + 2.0 * q[2]
    return ydd, C, Cr * rd, Crr * rd * rd + Cr * rdd, k


@numba.njit(inline="always")
def _gains(C, Cd, Cdd, c: Constants):
    """k1, k2, k3 of the resonant inverse v'' = k1 v' + k2 v + k3 y_d''."""
    w2m = c.omega_s * c.omega_s * c.mass
    D = 1.0 + w2m * C
    k1 = -2.0 * c.omega_s * (c.zeta_s + c.omega_s * c.mass * Cd) / D
    k2 = -c.omega_s * c.omega_s * (1.0 + c.mass * Cdd) / D
    return k1, k2, w2m / D


@numba.njit(error_model="numpy")
def independent_loop(n: int, c: Constants, logs: np.ndarray) -> None:
    """n samples of the paper loop from rest; logs[:, 0..2] = e, u_ff, u_fb."""
    modes = c.beta.shape[0]
    y_rb, v_rb = 0.0, 0.0
    eta, rate = np.zeros(modes), np.zeros(modes)
    x_fb, next_fb = np.zeros(c.Ak.shape[0]), np.zeros(c.Ak.shape[0])
    v, vd = 0.0, 0.0
    k_ref, k_ff = 0, 0
    w2 = c.omega_s * c.omega_s
    h = c.Ts / c.substeps
    for k in range(n):
        t = k * c.Ts
        # plant output at the POI
        r = c.r0 * (1.0 - math.cos(c.w * t))
        y = y_rb
        for i in range(modes):
            y += (c.ca[i] * math.cosh(c.beta[i] * r) + c.cb[i] * math.cos(c.beta[i] * r)) * eta[i]
        # error and feedback
        k_ref = _segment(t, c.times, k_ref)
        e = _position_and_acceleration(t, c.times, c.states, c.snaps, k_ref)[0] - y
        u_fb = c.Dk * e
        for j in range(x_fb.shape[0]):
            u_fb += c.Ck[j] * x_fb[j]
        # resonant feedforward output at t + advance
        ta = t + c.advance
        ydd, C, Cd, Cdd, k_ff = _signals(ta, c, k_ff)
        k1, k2, k3 = _gains(C, Cd, Cdd, c)
        u_ff = (1.0 + k2 / w2) * v + (k1 / w2 + 2.0 * c.zeta_s / c.omega_s) * vd + k3 / w2 * ydd
        logs[k, 0], logs[k, 1], logs[k, 2] = e, u_ff, u_fb
        # feedback update
        for i in range(x_fb.shape[0]):
            acc = c.Bk[i] * e
            for j in range(x_fb.shape[0]):
                acc += c.Ak[i, j] * x_fb[j]
            next_fb[i] = acc
        x_fb, next_fb = next_fb, x_fb
        # feedforward: classical RK4 from ta over Ts
        s0 = (ydd, C, Cd, Cdd)
        for m in range(c.substeps):
            tm = ta + m * h
            ydd1, C1, Cd1, Cdd1, k_ff = _signals(tm + h / 2.0, c, k_ff)
            ydd2, C2, Cd2, Cdd2, k_ff = _signals(tm + h, c, k_ff)
            g1 = _gains(s0[1], s0[2], s0[3], c)
            g2 = _gains(C1, Cd1, Cdd1, c)
            g3 = _gains(C2, Cd2, Cdd2, c)
            a0, a1 = vd, g1[1] * v + g1[0] * vd + g1[2] * s0[0]
            bv, bd = v + h / 2.0 * a0, vd + h / 2.0 * a1
            b0, b1 = bd, g2[1] * bv + g2[0] * bd + g2[2] * ydd1
            cv, cd = v + h / 2.0 * b0, vd + h / 2.0 * b1
            c0, c1 = cd, g2[1] * cv + g2[0] * cd + g2[2] * ydd1
            dv, dd = v + h * c0, vd + h * c1
            d0, d1 = dd, g3[1] * dv + g3[0] * dd + g3[2] * ydd2
            v += h / 6.0 * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
            vd += h / 6.0 * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
            s0 = (ydd2, C2, Cd2, Cdd2)
        # plant: exact ZOH of the rigid body and every mode
        u = u_ff + u_fb
        y_rb, v_rb = y_rb + c.rigid[0] * v_rb + c.rigid[1] * u, v_rb + c.rigid[2] * u
        for i in range(modes):
            p = c.phi[i]
            eta[i], rate[i] = (
                p[0] * eta[i] + p[1] * rate[i] + c.gamma[i, 0] * u,
                p[2] * eta[i] + p[3] * rate[i] + c.gamma[i, 1] * u,
            )


def run_independent(c: Constants, samples: int) -> np.ndarray:
    """Run the independent loop; (samples, 3): e, u_ff, u_fb."""
    logs = np.empty((samples, 3))
    independent_loop(samples, c, logs)
    return logs
