"""The norm-optimal input of a lifted map: u* = argmin ||e0 + J u||^2 + r ||u||^2 + s ||D u||^2.

e = e0 + J u is the error of a run (e0 without the input) and D the first difference
(u[k] - u[k-1], u[-1] = 0). Two ways to the same minimiser:
- `dense_optimal`: the normal equations (J^T J + r I + s D^T D) u = -J^T e0, by Cholesky;
  O(K^3), for runs of a few thousand samples.
- `riccati_optimal`: the LQ tracking problem of the run's LTV models (blocks.linearize.LiftedMap)
  by the backward Riccati recursion and a forward pass, O(K n^3): any length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from threadpoolctl import threadpool_limits

from blocks import BuildError
from blocks.linearize import LiftedMap
from blocks.memory import FLOAT_BYTES, require


@dataclass(frozen=True)
class Weights:
    """The weights r (on u^2) and s (on its rate (u[k] - u[k-1])^2), relative to 1 on e^2."""

    input: float
    rate: float


def difference_matrix(samples: int) -> np.ndarray:
    """D with (D u)[k] = u[k] - u[k-1], u[-1] = 0."""
    return np.eye(samples) - np.eye(samples, k=-1)


def normal_matrix(J: np.ndarray, weights: Weights) -> np.ndarray:
    """J^T J + r I + s D^T D, the Hessian (halved) of the cost."""
    D = difference_matrix(J.shape[1])
    return J.T @ J + weights.input * np.eye(J.shape[1]) + weights.rate * (D.T @ D)


def dense_optimal(J: np.ndarray, e0: np.ndarray, weights: Weights) -> np.ndarray:
    """u* from the normal equations of the dense lifted map J (one input, one output)."""
    require(3 * J.shape[1] ** 2 * FLOAT_BYTES, "method", f"the dense solve of {J.shape[1]} samples")
    factor = scipy.linalg.cho_factor(normal_matrix(J, weights))
    return -scipy.linalg.cho_solve(factor, J.T @ e0)


def riccati_optimal(lifted: LiftedMap, weights: Weights) -> np.ndarray:
    """u* by the backward Riccati recursion of the run's LTV models, with y0 as e0: (K, m)."""
    if weights.input <= 0.0 and weights.rate <= 0.0:
        raise BuildError("the Riccati solve needs input_weight > 0 or rate_weight > 0", "method")
    with threadpool_limits(1):  # small products: threads cost more than they give
        return _riccati(
            lifted.A, lifted.B, lifted.C, lifted.D, lifted.y0, weights.input, weights.rate
        )


def optimal_input(lifted: LiftedMap, weights: Weights, method: str = "riccati") -> np.ndarray:
    """u* (K,) of a one-input, one-output lifted map by `method`: riccati or dense."""
    if lifted.B.shape[2] != 1 or lifted.C.shape[1] != 1:
        raise BuildError("the optimal input is for one input and one output signal", "error")
    if method == "dense":
        return dense_optimal(lifted.dense(), lifted.y0[:, 0], weights)
    return riccati_optimal(lifted, weights)[:, 0]


def _riccati(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, e0: np.ndarray, r: float, s: float
) -> np.ndarray:
    """Minimise sum_k |e0[k] + C[k] z[k] + D[k] u[k]|^2 + r |u[k]|^2 + s |u[k] - u[k-1]|^2,
    z[k+1] = A[k] z[k] + B[k] u[k], z[0] = 0, u[-1] = 0, over the state zeta = [z; u[k-1]]:
    per sample the residual is c + H zeta + G u and zeta' = F zeta + E u. A loop over the
    samples of small dense products (numba compiles the same in ~20 s, more than it saves)."""
    K, n, m = A.shape[0], A.shape[1], B.shape[2]
    p = C.shape[1]
    H = np.zeros((p + 2 * m, n + m))
    G = np.zeros((p + 2 * m, m))
    F = np.zeros((n + m, n + m))
    E = np.zeros((n + m, m))
    c = np.zeros(p + 2 * m)
    G[p : p + m] = np.sqrt(r) * np.eye(m)
    G[p + m :] = np.sqrt(s) * np.eye(m)
    H[p + m :, n:] = -np.sqrt(s) * np.eye(m)
    E[n:] = np.eye(m)
    gains = np.zeros((K, m, n + m))
    offsets = np.zeros((K, m))
    P = np.zeros((n + m, n + m))
    q = np.zeros(n + m)
    for k in range(K - 1, -1, -1):
        H[:p, :n], G[:p], F[:n, :n], E[:n], c[:p] = C[k], D[k], A[k], B[k], e0[k]
        PF, PE = P @ F, P @ E
        Quz = G.T @ H + E.T @ PF
        solved = np.linalg.solve(G.T @ G + E.T @ PE, np.column_stack((Quz, G.T @ c + E.T @ q)))
        gain, offset = solved[:, :-1], solved[:, -1]
        gains[k], offsets[k] = -gain, -offset
        P = H.T @ H + F.T @ PF - Quz.T @ gain
        P = 0.5 * (P + P.T)
        q = H.T @ c + F.T @ q - Quz.T @ offset
    u = np.zeros((K, m))
    zeta = np.zeros(n + m)
    for k in range(K):
        F[:n, :n], E[:n] = A[k], B[k]
        u[k] = gains[k] @ zeta + offsets[k]
        zeta = F @ zeta + E @ u[k]
    return u
