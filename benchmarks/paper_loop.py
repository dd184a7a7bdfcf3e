"""The paper scenario's closed loop fused by hand: the baseline of the full-loop benchmark.

The same arithmetic as the engine's diagram (setpoint, POI, 5-mode beam with its sensor and
display outputs, PID, resonant LTV feedforward with RK4 substeps), with the same arrays,
taken from the built system's blocks, and the same numba functions the kernels call; only
the block structure is gone (the LTV inverse's constants are packed once, not per call).
"""

from __future__ import annotations

from pathlib import Path

import numba
import numpy as np

from blocks import System, load_spec
from controllers.ltv import LTVInverse, ltv_functions
from controllers.poi import poi_cosine_at
from controllers.setpoint import phase_state
from ltvff.study import SECTIONS, packaged_scenario
from plants.beam_kernels import bank_step, modal_compliance_dot, on_beam, rows_dot

PAPER = Path(packaged_scenario())
LOGGED = ("err.y", "ff.u", "fb.u")
RESONANT = ltv_functions(poi_cosine_at)


def paper_system(t_end: float | None = None) -> System:
    """The shipped paper scenario built, logging the error and the two forces."""
    overrides = ['sim.log=["err.y", "ff.u", "fb.u"]']
    if t_end is not None:
        overrides.append(f"sim.t_end={t_end}")
    return load_spec(PAPER, extra_sections=SECTIONS).with_overrides(overrides).build()


@numba.njit(error_model="numpy")
def fused_loop(n, Ts, sp, poi, plant, fb, ff, inv, logs):
    """n samples of the paper loop; logs[:, 0..2] = err, u_ff, u_fb."""
    times, states, snaps = sp
    beta, hyperbolic, trigonometric, length, rigid_phi, rigid_gamma, phi, gamma, rows = plant
    sensor_rows, display_rows = rows
    sensors, shape = np.zeros(sensor_rows.shape[0]), np.zeros(display_rows.shape[0])
    A, B, C, D, work = fb
    advance, substeps, dt = ff
    x_plant = np.zeros(2 + 2 * beta.shape[0])
    x_fb = np.zeros(A.shape[0])
    x_ff = np.zeros(2)
    for k in range(n):
        t = k * Ts
        position = phase_state(t, times, states, snaps)[0]
        r = on_beam(poi_cosine_at(t, poi)[0], length)
        y = x_plant[0] + modal_compliance_dot(
            r, length, beta, hyperbolic, trigonometric, x_plant, 2
        )
        rows_dot(sensor_rows, x_plant, 2, x_plant[0], sensors)  # the plant's other outputs
        rows_dot(display_rows, x_plant, 2, 0.0, shape)
        e = position - y
        u_fb = D[0, 0] * e
        for j in range(C.shape[1]):
            u_fb += C[0, j] * x_fb[j]
        u_ff = RESONANT.output(inv, t + advance, x_ff)
        logs[k, 0], logs[k, 1], logs[k, 2] = e, u_ff, u_fb
        for i in range(A.shape[0]):
            acc = B[i, 0] * e
            for j in range(A.shape[1]):
                acc += A[i, j] * x_fb[j]
            work[i] = acc
        for i in range(A.shape[0]):
            x_fb[i] = work[i]
        RESONANT.rk4_step(inv, x_ff, t + advance, dt, substeps)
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
        float(pl["length"][0]),
        pl["rigid_phi"],
        pl["rigid_gamma"],
        pl["phi"],
        pl["gamma"],
        (pl["sensor_rows"], pl["display_rows"]),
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


def run_fused(arguments: tuple, samples: int) -> np.ndarray:
    """Run the hand loop; (samples, 3): err, u_ff, u_fb."""
    logs = np.empty((samples, 3))
    fused_loop(samples, *arguments, logs)
    return logs
