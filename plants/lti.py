"""Frozen-POI LTI models of the modal beam: state space, frequency response, and
the protocol of the plant blocks that give theirs (FrozenBeamPlant)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import block_diag

from plants.modes import BeamModes, beam_modes
from plants.parameters import BeamParameters

if TYPE_CHECKING:
    from scipy.signal import StateSpace

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


@runtime_checkable
class FrozenBeamPlant(Protocol):
    """A plant block whose LTI model with the POI frozen is the modal beam of this module: what
    a controller checks its loop against (controllers.pid_blocks)."""

    def frozen_model(self) -> tuple[BeamParameters, int]:
        """The beam, with its damping, and the number of flexible modes of the frozen model."""
        ...


def _state_matrices(params: BeamParameters, modes: BeamModes) -> tuple[FloatArray, FloatArray]:
    """A and B for states [y_rb, y_rb', eta_1, eta_1', ...] (docs/model.md section 2)."""
    blocks = [
        np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]])
        for w, z in zip(modes.omega, modes.zeta, strict=True)
    ]
    b = np.zeros((2 + 2 * modes.n_modes, 1))
    b[1, 0] = 1.0 / params.mass
    b[3::2, 0] = modes.omega**2
    return block_diag(np.array([[0.0, 1.0], [0.0, 0.0]]), *blocks), b


def output_matrix(modes: BeamModes, positions: FloatArray) -> FloatArray:
    """Rows y(r) = y_rb + sum_i c_i(r) eta_i, one per position: the C of the modal models."""
    rows = np.zeros((positions.size, 2 + 2 * modes.n_modes))
    rows[:, 0] = 1.0
    rows[:, 2::2] = modes.compliance(positions).T
    return rows


def modal_state_space(
    params: BeamParameters, n_modes: int, r_p: float, sensors: Sequence[float] | None = None
) -> StateSpace:
    """Continuous LTI model from force u [N] to y(r_p) [m], then y at each sensor; r_p frozen."""
    from scipy.signal import StateSpace  # here, not at import: it costs ~1 s of a process's start

    modes = beam_modes(params, n_modes)
    a, b = _state_matrices(params, modes)
    positions = np.concatenate([[r_p], np.asarray(() if sensors is None else sensors, dtype=float)])
    c = output_matrix(modes, positions)
    return StateSpace(a, b, c, np.zeros((positions.size, 1)))


def to_control(ss: StateSpace) -> Any:
    """The same system as a python-control StateSpace, for users of that library."""
    try:
        import control
    except ImportError as error:
        raise ImportError("to_control needs python-control: pip install ltvff[control]") from error
    return control.ss(ss.A, ss.B, ss.C, ss.D)


def frequency_response(
    params: BeamParameters, n_modes: int, r_values: ArrayLike, freqs_hz: ArrayLike
) -> ComplexArray:
    """G(j 2 pi f, r) [m/N], shape (len(r_values), len(freqs_hz)), from the modal sum."""
    freqs = np.asarray(freqs_hz, dtype=float)
    if np.any(freqs <= 0):
        raise ValueError("frequencies must be > 0 Hz: the rigid body makes G infinite at 0 Hz")
    return modal_response(beam_modes(params, n_modes), r_values, 2j * np.pi * freqs)


def modal_response(modes: BeamModes, r_values: ArrayLike, s: ArrayLike) -> ComplexArray:
    """G(s, r) = 1/(m s^2) + sum_i c_i(r) w_i^2 / (s^2 + 2 z_i w_i s + w_i^2) [m/N] of the
    modes at the complex frequencies s (none 0), shape (len(r_values), len(s))."""
    s = np.asarray(s, dtype=complex)
    w, z = modes.omega[:, None], modes.zeta[:, None]
    resonances = w**2 / (s**2 + 2.0 * z * w * s + w**2)
    compliances = modes.compliance(np.atleast_1d(np.asarray(r_values, dtype=float)))
    return 1.0 / (modes.params.mass * s**2) + compliances.T @ resonances
