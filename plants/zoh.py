"""Exact zero-order-hold discretisations of the rigid body and of damped oscillators.

The beam plants (modal, FD exact) and the frozen-POI loop of controllers.margins discretise
their rigid body and every mode this way, block by block (one expm of a whole stiff state
matrix loses the stiff modes' precision).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla


def rigid_zoh(mass: float, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH of the rigid body y_rb'' = u/m: Phi (2x2) and Gamma (2,) on [y_rb, y_rb']."""
    return np.array([[1.0, Ts], [0.0, 1.0]]), np.array([Ts**2 / (2 * mass), Ts / mass])


def oscillator_zoh(
    omega: np.ndarray, zeta: np.ndarray, gain: np.ndarray, Ts: float
) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH of eta'' + 2 zeta omega eta' + omega^2 eta = gain u: Phi (n,2,2), Gamma (n,2)."""
    # expm of the 3x3 augmented block [[A, B], [0, 0]] Ts: exact for any damping, batched
    augmented = np.zeros((omega.size, 3, 3))
    augmented[:, 0, 1] = Ts
    augmented[:, 1, 0] = -(omega**2) * Ts
    augmented[:, 1, 1] = -2.0 * zeta * omega * Ts
    augmented[:, 1, 2] = gain * Ts
    exponential = sla.expm(augmented)
    return exponential[:, :2, :2], exponential[:, :2, 2]
