"""The paper scenario's closed loop fused by hand: the baseline of the full-loop benchmark.

The same arithmetic as the engine's diagram (setpoint, POI, 5-mode beam, PID, resonant LTV
feedforward with RK4 substeps), with the same arrays, taken from the built system's blocks, and
the same numba functions the kernels call; only the block structure is gone. As in the engine,
the beam's outputs that nothing reads (sensors, display points) are not computed.
"""

from __future__ import annotations

from pathlib import Path

import numba
import numpy as np

from blocks import System, load_spec
from controllers.ltv import (
    MEMO_FIELDS,
    LTVInverse,
    law_of,
    ltv_functions,
    memo_row,
    output_at,
    recalled,
    remember,
    stage_of,
)
from controllers.poi import poi_cosine_at
from controllers.setpoint import phase_row, phase_state_in
from ltvff.study import SECTIONS, packaged_scenario
from plants.beam_kernels import bank_step, modal_compliance_dot, on_beam

PAPER = Path(packaged_scenario())
LOGGED = ("err.y", "ff.u", "fb.u")
RESONANT = ltv_functions(poi_cosine_at)
# Called by name, not as RESONANT.x: numba inlines a global function, not a tuple's field.
signals_from, step_from = RESONANT.signals_from, RESONANT.step_from


def paper_system(t_end: float | None = None, overrides: tuple[str, ...] = ()) -> System:
    """The shipped paper scenario built, logging the error and the two forces (`overrides`:
    further `--set` lines, applied after that)."""
    lines = ['sim.log=["err.y", "ff.u", "fb.u"]']
    if t_end is not None:
        lines.append(f"sim.t_end={t_end}")
    return load_spec(PAPER, extra_sections=SECTIONS).with_overrides([*lines, *overrides]).build()


@numba.njit(error_model="numpy")
def fused_loop(n, Ts, sp, poi, plant, fb, ff, inv, memo, logs):
    """n samples of the paper loop; logs[:, 0..2] = err, u_ff, u_fb; the feedforward keeps
    its stages in `memo` and reads them there, as its kernels do."""
    times, states, snaps = sp
    beta, hyperbolic, trigonometric, one, length, rigid_phi, rigid_gamma, phi, gamma = plant
    A, B, C, D, work = fb
    advance, substeps, dt = ff
    law = law_of(inv)
    x_plant = np.zeros(2 + 2 * beta.shape[0])
    x_fb = np.zeros(A.shape[0])
    x_ff = np.zeros(2)
    setpoint_row, feedforward_row = 0, 0
    for k in range(n):
        t = k * Ts
        setpoint_row = phase_row(t, times, setpoint_row)
        position = phase_state_in(t, times, states, snaps, setpoint_row)[0]
        r = on_beam(poi_cosine_at(t, poi)[0], length)
        y = x_plant[0] + modal_compliance_dot(
            r, length, beta, hyperbolic, trigonometric, one, x_plant, 2
        )
        e = position - y
        u_fb = D[0, 0] * e
        for j in range(C.shape[1]):
            u_fb += C[0, j] * x_fb[j]
        ta, j = t + advance, memo_row(memo, t, dt)
        kept, signal = recalled(memo, j, 0, ta)
        if not kept:
            signal, feedforward_row = signals_from(inv, ta, feedforward_row)
            remember(memo, j, 0, ta, signal)
        stage = stage_of(law, signal)
        u_ff = output_at(law, stage, x_ff[0], x_ff[1])
        logs[k, 0], logs[k, 1], logs[k, 2] = e, u_ff, u_fb
        for i in range(A.shape[0]):
            acc = B[i, 0] * e
            for j in range(A.shape[1]):
                acc += A[i, j] * x_fb[j]
            work[i] = acc
        for i in range(A.shape[0]):
            x_fb[i] = work[i]
        feedforward_row = step_from(inv, stage, x_ff, ta, dt, substeps, feedforward_row, memo, j)
        bank_step(x_plant, rigid_phi, rigid_gamma, phi, gamma, u_ff + u_fb)


def fused_arguments(system: System) -> tuple:
    """The hand loop's arguments: the system's own kernel arrays, regrouped."""
    arrays = {
        path: block.kernel_params(block.rate * system.Ts) for path, block in system.blocks.items()
    }
    sp, fb, ff, pl = arrays["setpoint"], arrays["fb"], arrays["ff"], arrays["plant"]
    inv = LTVInverse(
        ff["law"][0],
        ff["mass"][0],
        ff["omega_s"][0],
        ff["zeta_s"][0],
        ff["compliance"],
        ff["poi"],
        ff["times"],
        ff["states"],
        ff["snaps"],
    )
    plant = (
        pl["beta"],
        pl["hyperbolic"],
        pl["trigonometric"],
        int(pl["one_exponential"][0]),
        float(pl["length"][0]),
        pl["rigid_phi"],
        pl["rigid_gamma"],
        pl["phi"],
        pl["gamma"],
    )
    return (
        system.Ts,
        (sp["times"], sp["states"], sp["snaps"]),
        arrays["poi"]["poi"],
        plant,
        (fb["A"], fb["B"], fb["C"], fb["D"], fb["work"].copy()),
        (float(ff["advance"][0]), int(ff["substeps"][0]), float(ff["dt"][0])),
        inv,
    )


def fused_memo(arguments: tuple, samples: int) -> np.ndarray:
    """An empty memo for the hand loop (as the engine's at a first run): every stage of
    every sample."""
    substeps = arguments[5][1]
    return np.full((samples, 1 + 2 * substeps, MEMO_FIELDS), np.nan)


def run_fused(arguments: tuple, samples: int, memo: np.ndarray | None = None) -> np.ndarray:
    """Run the hand loop with `memo` as it is (default: an empty one); (samples, 3): err,
    u_ff, u_fb."""
    logs = np.empty((samples, 3))
    memo = fused_memo(arguments, samples) if memo is None else memo
    fused_loop(samples, *arguments, memo, logs)
    return logs
