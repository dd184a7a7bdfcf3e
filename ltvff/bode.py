"""What a Bode plot of a plant draws: its response with the POI frozen, on a frequency grid
that reaches past the Nyquist frequency and the top mode. Computed where the plant is (the
job's process), drawn where matplotlib is (ltvff.figures.bode)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

BODE_POINTS = 2000
BODE_LOWEST_HZ = 10.0
BODE_HIGHEST_HZ = 1e4  # at least: the grid reaches past the Nyquist frequency and the top mode


class FrozenPlant(Protocol):
    """A plant whose Bode plot can be drawn: its response with the POI frozen at each r_p, and
    the modes of that model (their omega [rad/s] bound the frequency grid)."""

    def frequency_response(self, positions: ArrayLike, omega: ArrayLike) -> np.ndarray: ...

    def bode_modes(self) -> int: ...

    def frozen_modes(self) -> Any: ...


@dataclass(frozen=True)
class BodeResponse:
    """G(j 2 pi f, r_p) [m/N] at each frozen position (rows) and frequency f [Hz] (columns),
    the Nyquist frequency [Hz] of the sample time and the number of modes of the model."""

    freqs_hz: np.ndarray
    positions: np.ndarray
    response: np.ndarray
    nyquist_hz: float
    modes: int


def _bode_frequencies(plant: FrozenPlant, nyquist_hz: float) -> np.ndarray:
    """A log grid from 10 Hz past both the Nyquist frequency and the plant's highest mode."""
    top_mode = plant.frozen_modes().omega.max(initial=0.0) / (2.0 * np.pi)
    top = max(BODE_HIGHEST_HZ, 2.0 * top_mode, 2.0 * nyquist_hz)
    return np.geomspace(BODE_LOWEST_HZ, top, BODE_POINTS)


def bode_response(plant: FrozenPlant, positions: Sequence[float], Ts: float) -> BodeResponse:
    """The plant's response frozen at each of `positions`, for its sample time Ts."""
    nyquist = 0.5 / Ts
    freqs = _bode_frequencies(plant, nyquist)
    r_list = np.atleast_1d(np.asarray(positions, dtype=float))
    response = plant.frequency_response(r_list, 2.0 * np.pi * freqs)
    return BodeResponse(freqs, r_list, response, nyquist, plant.bode_modes())
