"""Reference computations of the plant tests that the library itself does not need."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from plants.fd import fd_beam_matrices
from plants.parameters import BeamParameters


def fd_static_deflection(params: BeamParameters, n_intervals: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and FD quasi-static deflection per unit force (rigid acceleration 1/m removed)."""
    beam = fd_beam_matrices(params, n_intervals)
    load = beam.b - beam.mass / beam.total_mass
    # pin y_0 = 0 to remove the null space (the dropped row 0 lands in the unused band corner)
    pinned = sla.solveh_banded(beam.K_banded[:, 1:], load[1:])
    deflection = np.concatenate(([0.0], pinned))
    return beam.r, deflection - (beam.mass @ deflection) / beam.total_mass
