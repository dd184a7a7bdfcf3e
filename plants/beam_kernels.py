"""Allocation-free numba arithmetic of the beam plants, shared by block kernels and benchmarks,
and the oscillator bank's update kernel with the layout of its arrays (bank_arrays).

State layouts (one flat vector per block):
    oscillator bank (modal plant, FD exact):  [y_rb, y_rb', eta_1 .. eta_n, eta_1' .. eta_n']
    FD implicit:                              [y_rb, y_rb', q_0 .. q_N, q_0' .. q_N']
with the rigid body kept apart from the deflection (centimetres against nanometres).
"""

from __future__ import annotations

import numba
import numpy as np

from blocks.loop_cache import kernel_helper

# Inlined into the calling kernel at numba IR level: no call boundary, so no reference counting
# of the array arguments per call (~10 ns each, the engine's measurement in blocks.kernels).
inline = numba.njit(inline="always")


@inline
def rigid_step(x: np.ndarray, phi: np.ndarray, gamma: np.ndarray, u: float) -> None:
    """[y_rb, y_rb'] <- phi [y_rb, y_rb'] + gamma u: the rigid body's exact ZOH, in place."""
    position, velocity = x[0], x[1]
    x[0] = phi[0, 0] * position + phi[0, 1] * velocity + gamma[0] * u
    x[1] = phi[1, 0] * position + phi[1, 1] * velocity + gamma[1] * u


@inline
def bank_step(
    x: np.ndarray,
    rigid_phi: np.ndarray,
    rigid_gamma: np.ndarray,
    phi: np.ndarray,
    gamma: np.ndarray,
    u: float,
) -> None:
    """Exact ZOH of the rigid body and of n oscillators, in place; phi (4, n) holds the 2x2
    blocks as rows [p00, p01, p10, p11], gamma (2, n) the input columns."""
    rigid_step(x, rigid_phi, rigid_gamma, u)
    n = phi.shape[1]
    for i in range(n):
        eta, rate = x[2 + i], x[2 + n + i]
        x[2 + i] = phi[0, i] * eta + phi[1, i] * rate + gamma[0, i] * u
        x[2 + n + i] = phi[2, i] * eta + phi[3, i] * rate + gamma[1, i] * u


def bank_arrays(
    phi: np.ndarray, gamma: np.ndarray, rigid_phi: np.ndarray, rigid_gamma: np.ndarray
) -> dict[str, np.ndarray]:
    """Kernel arrays of the exact ZOH of the rigid body and of n oscillators (phi (n, 2, 2),
    gamma (n, 2), as plants.zoh returns them), in the layout of bank_step, for bank_update."""
    return {
        "rigid_phi": np.ascontiguousarray(rigid_phi),
        "rigid_gamma": np.ascontiguousarray(rigid_gamma),
        "phi": np.ascontiguousarray(phi.reshape(-1, 4).T),
        "gamma": np.ascontiguousarray(gamma.T),
    }


@numba.njit(error_model="numpy")
def bank_update(t, p, x, u):
    """Update kernel of the oscillator-bank plants (modal, FD exact): exact ZOH of every mode."""
    bank_step(x, p.rigid_phi, p.rigid_gamma, p.phi, p.gamma, u.force[0])


@inline
def row_dot(rows: np.ndarray, m: int, x: np.ndarray, offset: int) -> float:
    """sum_i rows[m, i] x[offset + i]: one fixed output row applied to part of the state.
    Four partial sums: without fastmath a single one is a chain of dependent adds."""
    n = rows.shape[1]
    a0 = a1 = a2 = a3 = 0.0
    for k in range(n // 4):  # (a stepped range would not unroll as well)
        i = 4 * k
        a0 += rows[m, i] * x[offset + i]
        a1 += rows[m, i + 1] * x[offset + i + 1]
        a2 += rows[m, i + 2] * x[offset + i + 2]
        a3 += rows[m, i + 3] * x[offset + i + 3]
    for i in range(n - n % 4, n):
        a0 += rows[m, i] * x[offset + i]
    return (a0 + a1) + (a2 + a3)


@inline
def rows_dot(rows: np.ndarray, x: np.ndarray, offset: int, bias: float, out: np.ndarray) -> None:
    """out[m] = bias + rows[m] . x[offset:]: fixed output rows (sensors, display points), for
    as many rows as `out` holds (none for an output nobody reads: Block.optional_outputs)."""
    for m in range(out.shape[0]):
        out[m] = bias + row_dot(rows, m, x, offset)


@inline
def columns_dot(
    columns: np.ndarray, x: np.ndarray, offset: int, bias: float, out: np.ndarray
) -> None:
    """out = bias + columns.T x[offset:] for as many outputs as `out` holds (as rows_dot):
    the rows of many points kept as columns (n, points), so that the loop over the points
    is the inner one, which LLVM vectorizes (measured: 23 instead of 60 ns for 21 points)."""
    for m in range(out.shape[0]):
        out[m] = bias
    for i in range(columns.shape[0]):
        weight = x[offset + i]
        for m in range(out.shape[0]):
            out[m] += columns[i, m] * weight


@kernel_helper
def on_beam(r: float, length: float) -> float:
    """r clipped to [0, L] when within 1e-12 L of it; NaN farther off (stops the run, named)."""
    tolerance = 1e-12 * length
    if r < -tolerance or r > length + tolerance or r != r:
        return np.nan
    return min(max(r, 0.0), length)


# The largest beta_i L for which modal_compliance_dot takes one exponential per mode: e^(beta r)
# stays far from overflow (e^709) and its weight H e^(-beta L) far from the subnormals.
ONE_EXPONENTIAL_LIMIT = 300.0


@kernel_helper
def modal_compliance_dot(
    r: float,
    length: float,
    beta: np.ndarray,
    hyperbolic: np.ndarray,
    trigonometric: np.ndarray,
    one_exponential: int,
    x: np.ndarray,
    offset: int,
) -> float:
    """sum_i c_i(r) x[offset + i] with the modal compliances
    c_i(r) = H_i (e^{beta_i (r - L)} + e^{-beta_i (r + L)}) + T_i cos(beta_i r):
    the overflow-free form of plants.modes (cosh(beta r)/cosh(beta L) without cosh); the
    coefficients come from plants.modes_blocks.compliance_coefficients. The first
    `one_exponential` modes (beta_i L <= ONE_EXPONENTIAL_LIMIT) hold H_i e^{-beta_i L} in
    `hyperbolic` and take one exponential, E = e^{beta_i r}: H_i e^{-beta_i L} (E + 1/E).

    Four modes at a time, their four cosines first: libm's cosine right after an exponential
    costs some 25 ns more (measured on the paper loop with ff_none: 182 instead of 317 ns per
    sample); the terms are the same, summed in the same order.
    """
    acc = 0.0
    at = r, r - length, -(r + length)
    n, ones = beta.shape[0], one_exponential
    for k in range(n // 4):
        i = 4 * k
        c0, c1 = np.cos(beta[i] * r), np.cos(beta[i + 1] * r)
        c2, c3 = np.cos(beta[i + 2] * r), np.cos(beta[i + 3] * r)
        t0 = _modal_term(i < ones, c0, at, beta[i], hyperbolic[i], trigonometric[i])
        t1 = _modal_term(i + 1 < ones, c1, at, beta[i + 1], hyperbolic[i + 1], trigonometric[i + 1])
        t2 = _modal_term(i + 2 < ones, c2, at, beta[i + 2], hyperbolic[i + 2], trigonometric[i + 2])
        t3 = _modal_term(i + 3 < ones, c3, at, beta[i + 3], hyperbolic[i + 3], trigonometric[i + 3])
        j = offset + i
        acc = (((acc + t0 * x[j]) + t1 * x[j + 1]) + t2 * x[j + 2]) + t3 * x[j + 3]
    for i in range(n - n % 4, n):
        cosine = np.cos(beta[i] * r)
        term = _modal_term(i < ones, cosine, at, beta[i], hyperbolic[i], trigonometric[i])
        acc += term * x[offset + i]
    return acc


@kernel_helper
def _modal_term(
    one_exponential: bool,
    cosine: float,
    at: tuple[float, float, float],
    beta: float,
    hyperbolic: float,
    trigonometric: float,
) -> float:
    """c_i(r) of modal_compliance_dot from its mode's numbers, given cos(beta_i r) and at = (r,
    r - L, -(r + L)): one exponential or two (a scalar helper: the branch is not the kernel's)."""
    r, below, above = at
    if one_exponential:
        e = np.exp(beta * r)
        part = hyperbolic * (e + 1.0 / e)
    else:
        part = hyperbolic * (np.exp(beta * below) + np.exp(beta * above))
    return part + trigonometric * cosine


@inline
def hermite_weights(
    r: float, nodes: np.ndarray, inv_h: float
) -> tuple[int, float, float, float, float]:
    """Interval j and weights with y(r) = w0 y_j + w1 y'_j + w2 y_{j+1} + w3 y'_{j+1} (cubic
    Hermite, C1 in r; the same as plants.fd.hermite_output_row on the uniform grid `nodes`)."""
    j = min(max(int(r * inv_h), 0), nodes.shape[0] - 2)
    t = (r - nodes[j]) * inv_h
    h = nodes[j + 1] - nodes[j]
    t2 = t * t
    t3 = t2 * t
    return (
        j,
        2.0 * t3 - 3.0 * t2 + 1.0,
        h * (t3 - 2.0 * t2 + t),
        3.0 * t2 - 2.0 * t3,
        h * (t3 - t2),
    )


@inline
def modal_hermite_dot(
    r: float,
    nodes: np.ndarray,
    inv_h: float,
    values: np.ndarray,
    slopes: np.ndarray,
    x: np.ndarray,
    offset: int,
) -> float:
    """Deflection at r of modal coordinates x[offset:], from the nodal rows of the FD modes
    (values) and of their slopes: one pass over the modes, four rows. NaN for r NaN."""
    if r != r:
        return np.nan
    j, w0, w1, w2, w3 = hermite_weights(r, nodes, inv_h)
    n = values.shape[1]
    a0 = a1 = a2 = a3 = 0.0
    for k in range(n // 4):
        i = 4 * k
        a0 += (w0 * values[j, i] + w1 * slopes[j, i]) * x[offset + i]
        a1 += (w0 * values[j, i + 1] + w1 * slopes[j, i + 1]) * x[offset + i + 1]
        a2 += (w0 * values[j, i + 2] + w1 * slopes[j, i + 2]) * x[offset + i + 2]
        a3 += (w0 * values[j, i + 3] + w1 * slopes[j, i + 3]) * x[offset + i + 3]
        a0 += (w2 * values[j + 1, i] + w3 * slopes[j + 1, i]) * x[offset + i]
        a1 += (w2 * values[j + 1, i + 1] + w3 * slopes[j + 1, i + 1]) * x[offset + i + 1]
        a2 += (w2 * values[j + 1, i + 2] + w3 * slopes[j + 1, i + 2]) * x[offset + i + 2]
        a3 += (w2 * values[j + 1, i + 3] + w3 * slopes[j + 1, i + 3]) * x[offset + i + 3]
    for i in range(n - n % 4, n):
        a0 += (w0 * values[j, i] + w1 * slopes[j, i]) * x[offset + i]
        a0 += (w2 * values[j + 1, i] + w3 * slopes[j + 1, i]) * x[offset + i]
    return (a0 + a1) + (a2 + a3)


@inline
def window_dot(
    starts: np.ndarray, weights: np.ndarray, m: int, x: np.ndarray, offset: int
) -> float:
    """sum_k weights[m, k] x[offset + starts[m] + k]: a sparse nodal row kept as a window."""
    base = offset + starts[m]
    acc = 0.0
    for k in range(weights.shape[1]):
        acc += weights[m, k] * x[base + k]
    return acc


@inline
def windows_dot(
    starts: np.ndarray,
    weights: np.ndarray,
    x: np.ndarray,
    offset: int,
    bias: float,
    out: np.ndarray,
) -> None:
    """out[m] = bias + window row m applied to the nodal values x[offset:], for as many rows
    as `out` holds (as rows_dot)."""
    for m in range(out.shape[0]):
        out[m] = bias + window_dot(starts, weights, m, x, offset)


@inline
def nodal_hermite(
    r: float,
    nodes: np.ndarray,
    inv_h: float,
    slope_starts: np.ndarray,
    slope_weights: np.ndarray,
    x: np.ndarray,
    offset: int,
) -> float:
    """Deflection at r from nodal values x[offset:], slopes by the five-point stencils: O(1).
    NaN for r NaN."""
    if r != r:
        return np.nan
    j, w0, w1, w2, w3 = hermite_weights(r, nodes, inv_h)
    return (
        w0 * x[offset + j]
        + w1 * window_dot(slope_starts, slope_weights, j, x, offset)
        + w2 * x[offset + j + 1]
        + w3 * window_dot(slope_starts, slope_weights, j + 1, x, offset)
    )


@inline
def banded_cholesky_solve(c: np.ndarray, b: np.ndarray) -> None:
    """b <- S^-1 b for S = U^T U, U upper pentadiagonal, given c = substitution_coefficients(U)
    (rows 1 / U_jj, then the forward and backward multipliers): each step is
    z_j = (b_j / U_jj - c_j z_(j-2)) - c'_j z_(j-1) with the last two z in registers, so one
    multiply and one subtract per node are on the chain of dependent operations (n >= 3)."""
    n = b.shape[0]
    older = b[0] * c[0, 0]  # U^T z = b, forward
    last = b[1] * c[0, 1] - c[1, 1] * older
    b[0], b[1] = older, last
    for j in range(2, n):
        z = (b[j] * c[0, j] - c[2, j] * older) - c[1, j] * last
        b[j] = z
        older, last = last, z
    older = b[n - 1] * c[0, n - 1]  # U x = z, backward
    last = b[n - 2] * c[0, n - 2] - c[3, n - 2] * older
    b[n - 1], b[n - 2] = older, last
    for k in range(n - 2):
        i = n - 3 - k
        z = (b[i] * c[0, i] - c[4, i] * older) - c[3, i] * last
        b[i] = z
        older, last = last, z


@inline
def banded_row(ab: np.ndarray, w: np.ndarray, j: int) -> float:
    """(A w)_j for symmetric pentadiagonal A in upper banded storage, summed in the order of
    plants.fd.symmetric_banded_matvec (diagonal, first off-diagonals, second off-diagonals)."""
    n = w.shape[0]
    acc = ab[2, j] * w[j]
    if j + 1 < n:
        acc += ab[1, j + 1] * w[j + 1]
    if j >= 1:
        acc += ab[1, j] * w[j - 1]
    if j + 2 < n:
        acc += ab[0, j + 2] * w[j + 2]
    if j >= 2:
        acc += ab[0, j] * w[j - 2]
    return acc


@inline
def load_minus_stiffness(
    ab: np.ndarray, w: np.ndarray, load: np.ndarray, u: float, h: float, out: np.ndarray
) -> None:
    """out = h (load u - A w), A symmetric pentadiagonal (upper banded): one pass, the interior
    rows without branches (n >= 5)."""
    n = w.shape[0]
    for j in (0, 1, n - 2, n - 1):
        out[j] = h * (load[j] * u - banded_row(ab, w, j))
    second, first, diagonal = ab[0], ab[1], ab[2]
    for k in range(n - 4):
        j = k + 2
        acc = (
            diagonal[j] * w[j]
            + first[j + 1] * w[j + 1]
            + first[j] * w[j - 1]
            + second[j + 2] * w[j + 2]
            + second[j] * w[j - 2]
        )
        out[j] = h * (load[j] * u - acc)


@inline
def remove_mean(x: np.ndarray, offset: int, mass: np.ndarray) -> None:
    """x[offset:offset + n] -= its mass-weighted mean: no rigid motion left in the deflection."""
    n = mass.shape[0]
    moment, total = 0.0, 0.0
    for j in range(n):
        moment += mass[j] * x[offset + j]
        total += mass[j]
    mean = moment / total
    for j in range(n):
        x[offset + j] -= mean


@inline
def cn_substeps(
    x: np.ndarray,
    stiffness: np.ndarray,
    coefficients: np.ndarray,
    load: np.ndarray,
    h: float,
    lag: float,
    substeps: int,
    u: float,
    mass: np.ndarray,
    lagged: np.ndarray,
    dv: np.ndarray,
) -> None:
    """The deflection part of plants.fd.fd_cn_step, in place on x = [., ., q, q'] (see there):
    per substep S dv = h (f u - K (q + lag v)), q += h v + h dv / 2, v += dv; then the rounding's
    momentum leak is removed. `lagged` and `dv` are scratch vectors of the nodal length."""
    n = load.shape[0]
    q, v = 2, 2 + n
    for _ in range(substeps):
        for j in range(n):
            lagged[j] = x[q + j] + lag * x[v + j]
        load_minus_stiffness(stiffness, lagged, load, u, h, dv)
        banded_cholesky_solve(coefficients, dv)
        for j in range(n):
            x[q + j] = x[q + j] + h * x[v + j] + (h / 2.0) * dv[j]
            x[v + j] += dv[j]
    remove_mean(x, q, mass)
    remove_mean(x, v, mass)
