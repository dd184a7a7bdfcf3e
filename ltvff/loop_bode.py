"""What `ltvff bode` computes for a linearized diagram (blocks.linearize): its frequency response
on a log grid up to Nyquist, and for a loop cut at one signal the loop gain and its margins.

Perturbing a signal s of a negative-feedback loop and reading s as perturbed gives the
sensitivity S = (I + L)^-1 of the loop gain L at s, so L = S^-1 - I: with S = (A, B, C, D),
L = (A - B D^-1 C, B D^-1, -D^-1 C, D^-1 - I), exactly, without the cancellation of 1/S - 1
where |L| is small. A is the closed loop (stability), A - B D^-1 C the loop opened at s. The
margins follow controllers.margins: crossings found on a dense grid up to Nyquist, each refined
on L itself. Drawn by ltvff.figures.linearized_bode; matplotlib is not imported here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from blocks import BuildError
from blocks.linearize import LinearModel
from controllers.margins import frequency_grid, gain_margin, modulus_margin, phase_margin

RESPONSE_POINTS = 800  # of the grid written and drawn
LOWEST_HZ = 1.0  # the grid's start, unless Nyquist is within two decades of it
MARGIN_LOWEST_HZ = 0.1  # the dense grid the margins' crossings are searched on (or 3 decades)
MARGIN_POINTS = 6000


def frequencies_hz(dt: float, points: int = RESPONSE_POINTS) -> np.ndarray:
    """A log grid from 1 Hz (or a hundredth of Nyquist, if lower) up to Nyquist 1/(2 dt)."""
    nyquist = 0.5 / dt
    return np.geomspace(min(LOWEST_HZ, nyquist / 100.0), nyquist, points)


def response(model: LinearModel, freqs_hz: np.ndarray) -> np.ndarray:
    """G(e^{j 2 pi f dt}) at the frequencies f [Hz]: (len(f), outputs, inputs)."""
    return model.frequency_response(2.0 * math.pi * freqs_hz)


def magnitude_phase(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """|G| and its phase [deg] of a response (frequencies, p, m), each (p, m, frequencies): the
    phase unwrapped along frequency from a start in (-270, 90] deg, so that a loop with an
    integrator around a double integrator reads -270 deg at low frequency, not +90."""
    per_pair = np.moveaxis(values, 0, -1)
    phase = np.degrees(np.unwrap(np.angle(per_pair), axis=-1))
    phase -= 360.0 * (phase[..., :1] > 90.0)
    return np.abs(per_pair), phase


def loop_gain(sensitivity: LinearModel) -> LinearModel:
    """The loop gain L = S^-1 - I at a signal from its sensitivity S (the signal perturbed and
    read): a BuildError, keyed --loop, when S has no inverse (its D is singular)."""
    A, B, C, D = sensitivity
    try:
        D_inv = np.linalg.inv(D)
    except np.linalg.LinAlgError:
        raise BuildError(
            f"the map from {', '.join(sensitivity.inputs)} to itself has a singular "
            "feedthrough D: it is no loop's sensitivity (I + L)^-1",
            "--loop",
        ) from None
    return replace(
        sensitivity,
        A=A - B @ D_inv @ C,
        B=B @ D_inv,
        C=-D_inv @ C,
        D=D_inv - np.eye(D.shape[0]),
    )


@dataclass(frozen=True)
class Margins:
    """The stability and margins of the loop at one time; frequencies in Hz, None where no
    crossing exists (the gain margin in dB, from the -180 deg crossing nearest 0 dB)."""

    t: float
    stable: bool
    spectral_radius: float
    gain_margin_db: float | None
    gain_margin_hz: float | None
    phase_margin_deg: float | None
    crossover_hz: float | None
    modulus_margin: float
    modulus_margin_hz: float

    def summary(self) -> str:
        """The margins in a few words, as `ltvff bode --loop` prints them."""
        crossover = "no unit-gain crossover"
        if self.crossover_hz is not None:
            crossover = f"crossover {self.crossover_hz:.4g} Hz, phase margin "
            crossover += f"{self.phase_margin_deg:.3g} deg"
        gain = (
            "no gain margin"
            if self.gain_margin_db is None
            else f"gain margin {self.gain_margin_db:.3g} dB at {self.gain_margin_hz:.4g} Hz"
        )
        stability = "stable" if self.stable else "UNSTABLE"
        return f"{stability}, {crossover}, {gain}"


def loop_margins(sensitivity: LinearModel) -> Margins:
    """The margins of the loop gain at a scalar signal, from its sensitivity S; stability from
    the eigenvalues of the closed loop (S's A). A signal in no loop is refused."""
    if sensitivity.D.shape != (1, 1):
        raise BuildError(
            f"margins are of a scalar loop; {sensitivity.inputs[0].partition('[')[0]} has "
            f"width {sensitivity.D.shape[0]}",
            "--loop",
        )
    loop = loop_gain(sensitivity)

    def gain(omega: np.ndarray) -> np.ndarray:
        """L at angular frequencies omega [rad/s]."""
        return loop.frequency_response(omega)[:, 0, 0]

    lowest = min(MARGIN_LOWEST_HZ, 0.5 / sensitivity.dt / 1000.0)
    omega = frequency_grid(sensitivity.dt, lowest, MARGIN_POINTS)
    values = gain(omega)
    if not np.any(values):
        raise BuildError(
            f"no feedback loop passes through {sensitivity.inputs[0]}: its loop gain is 0",
            "--loop",
        )
    gm, w_gm = gain_margin(gain, omega, values)
    pm, w_pm = phase_margin(gain, omega, values)
    mm, w_mm = modulus_margin(gain, omega, values)
    eigenvalues = np.linalg.eigvals(sensitivity.A) if sensitivity.A.size else np.zeros(1)
    radius = float(np.max(np.abs(eigenvalues)))
    return Margins(
        t=sensitivity.t,
        stable=radius < 1.0,
        spectral_radius=radius,
        gain_margin_db=20.0 * math.log10(gm) if math.isfinite(gm) else None,
        gain_margin_hz=_hz(w_gm),
        phase_margin_deg=_finite(pm),
        crossover_hz=_hz(w_pm),
        modulus_margin=mm,
        modulus_margin_hz=w_mm / (2.0 * math.pi),
    )


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _hz(omega: float) -> float | None:
    return _finite(omega / (2.0 * math.pi))


def model_document(model: LinearModel, freqs_hz: np.ndarray, loop: bool) -> dict[str, Any]:
    """One time's entry of bode.json: the model, its response, and with `loop` the loop gain's."""
    magnitude, phase = magnitude_phase(response(model, freqs_hz))
    document: dict[str, Any] = {
        "t": model.t,
        "states": list(model.states),
        "frequency_hz": freqs_hz.tolist(),
        "magnitude": magnitude.tolist(),
        "phase_deg": phase.tolist(),
        **{name: matrix.tolist() for name, matrix in zip("ABCD", model, strict=True)},
    }
    if loop:
        loop_magnitude, loop_phase = magnitude_phase(response(loop_gain(model), freqs_hz))
        document["loop_gain"] = {
            "magnitude": loop_magnitude.tolist(),
            "phase_deg": loop_phase.tolist(),
        }
    return document


def bode_document(
    scenario: str,
    models: Sequence[LinearModel],
    freqs_hz: np.ndarray,
    margins: Sequence[Margins] | None = None,
) -> dict[str, Any]:
    """bode.json: the models at each time with their responses; with margins, those of the loop
    gain at the signal the models perturb and read."""
    first = models[0]
    document: dict[str, Any] = {
        "scenario": scenario,
        "inputs": list(first.inputs),
        "outputs": list(first.outputs),
        "dt": first.dt,
        "exact": all(model.exact for model in models),
        "models": [model_document(model, freqs_hz, margins is not None) for model in models],
    }
    if margins is not None:
        document["loop"] = first.inputs[0]
        document["margins"] = [asdict(m) for m in margins]
    return document
