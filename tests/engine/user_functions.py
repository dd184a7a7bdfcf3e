"""njit functions of time that specs name as 'tests.engine.user_functions:NAME'."""

import numba
import numpy as np


@numba.njit
def damped_cosine(t: float) -> float:
    """exp(-t) cos(5 t)."""
    return np.exp(-t) * np.cos(5.0 * t)
