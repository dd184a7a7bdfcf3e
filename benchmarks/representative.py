"""The representative loop of the engine speed benchmarks, as a diagram and as one hand loop.

    reference (sine) -> error (sum "+-") -> controller (4-state discrete, D != 0)
        -> actuator (gain) -> plant (12 states, exact ZOH, y = c(t) . x) -> error.u2

The plant is a user-defined block written here, outside the engine: a rigid body and five
lightly damped modes of a flexible beam, seen through an output row c(t) computed each sample
by the user's njit function `output_row` (the mode weights swing as cos of time, as for a
moving point of interest). `run_handwritten` does the same arithmetic in one fused njit loop.

    design = representative_design()
    results = build_system(design).run(samples=100_000, progress=False)
    by_hand = run_handwritten(design, 100_000)  # same keys as LOGGED; equal bit for bit here
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import Any, NamedTuple

import numba
import numpy as np
import scipy.linalg

from blocks import Block, BuildError, Diagram, Param, System, kernel

TS = 1e-4  # base sample time [s]: 10 kHz
LOGGED = ("error.y", "actuator.y", "plant.y")  # the error, the control force, the plant output

MASS = 2.0  # [kg]
MODE_HZ = np.array([12.0, 33.1, 64.8, 107.2, 160.1])
MODE_DAMPING = np.array([0.02, 0.015, 0.012, 0.01, 0.01])
MODE_INPUT = np.full(5, 2.0 / MASS)  # modal force gains (mass-normalised shapes at the actuator)
MODE_SENSOR_WEIGHTS = np.array([1.0, -1.0, 1.0, -1.0, 1.0])  # mode shapes at the sensed point
SWEEP_RAD_S = 2.0 * np.pi * 0.1  # the sensed point moves: mode weights go as cos(SWEEP t)

CROSSOVER_HZ = 1.0
ACTUATOR_GAIN = 2.5  # [N/V]
REFERENCE_AMPLITUDE = 0.05  # [m]
REFERENCE_HZ = 0.5


class StateSpaceMatrices(NamedTuple):
    """A, B, C, D of a SISO state-space system (B a column, C a row, D 1x1)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray


# --- the user's njit functions ------------------------------------------------------------


@numba.njit
def output_row(t: float, row: np.ndarray) -> None:
    """c(t) into `row`: weight 1 on the rigid position, each mode's weight times cos(SWEEP t)."""
    sweep = np.cos(SWEEP_RAD_S * t)
    row[0] = 1.0
    row[1] = 0.0
    for i in range(MODE_SENSOR_WEIGHTS.shape[0]):
        row[2 + 2 * i] = MODE_SENSOR_WEIGHTS[i] * sweep
        row[3 + 2 * i] = 0.0


@numba.njit
def dot(a: np.ndarray, b: np.ndarray) -> float:
    """a . b, summed from index 0 up (the order of the engine's matvec)."""
    acc = 0.0
    for j in range(a.shape[0]):
        acc += a[j] * b[j]
    return acc


@numba.njit
def step_state(A: np.ndarray, b: np.ndarray, x: np.ndarray, u: float, work: np.ndarray) -> None:
    """x <- A x + b u in place, through the scratch vector `work` (no allocation)."""
    for i in range(x.shape[0]):
        acc = 0.0
        for j in range(x.shape[0]):
            acc += A[i, j] * x[j]
        work[i] = acc + b[i] * u
    for i in range(x.shape[0]):
        x[i] = work[i]


# --- the user's block ----------------------------------------------------------------------


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation (Ad, Bd) of x' = A x + B u at sample time dt."""
    n, m = A.shape[0], B.shape[1]
    augmented = np.zeros((n + m, n + m))
    augmented[:n, :n], augmented[:n, n:] = A, B
    exponential = scipy.linalg.expm(augmented * dt)
    return exponential[:n, :n].copy(), exponential[:n, n:].copy()


@cache
def _plant_output_kernel(row_function: Callable[[float, np.ndarray], None]) -> Any:
    """The output kernel y = c(t) . x, calling the user's `row_function` (one per function)."""

    @numba.njit(error_model="numpy")  # what @blocks.kernel does, for a closure
    def output(t, p, x, u, y):
        row_function(t, p.row)
        y.y[0] = dot(p.row, x)

    return output


class TimeVaryingOutputPlant(Block):
    """x+ = Ad x + Bd u (exact ZOH of x' = A x + B u at the block's dt), y = c(t) . x."""

    type_name = "time_varying_output_plant"
    A = Param(doc="continuous-time state matrix (n x n)", shape=(None, None))
    B = Param(doc="continuous-time input vector (n)", shape=(None,))
    row_function = Param(doc="njit f(t, row) writing the output row c(t) into row", kind="function")
    inputs = {"u": 1}
    outputs = {"y": 1}
    feedthrough = {"y": ()}

    def check(self) -> None:
        n = self.A.shape[0]
        if self.A.shape != (n, n):
            raise BuildError(f"must be square, got shape {self.A.shape}", "A")
        if self.B.shape != (n,):
            raise BuildError(f"must have {n} entries (A is {n}x{n}), got {self.B.shape}", "B")

    def n_states(self) -> int:
        return int(self.A.shape[0])

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        Ad, Bd = zoh(self.A, self.B.reshape(-1, 1), dt)
        n = self.n_states()
        return {"Ad": Ad, "Bd": Bd[:, 0].copy(), "row": np.zeros(n), "work": np.zeros(n)}

    @kernel
    def update(t, p, x, u):
        step_state(p.Ad, p.Bd, x, u.u[0], p.work)

    def kernels(self) -> tuple[Any, Any]:
        return _plant_output_kernel(self.row_function), self.update


# --- the design ----------------------------------------------------------------------------


def flexible_plant() -> tuple[np.ndarray, np.ndarray]:
    """Continuous (A, B) of states [p, p', q1, q1', ..., q5, q5']: rigid body and five modes."""
    omega = 2.0 * np.pi * MODE_HZ
    modes = [
        np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]])
        for w, z in zip(omega, MODE_DAMPING, strict=True)
    ]
    A = scipy.linalg.block_diag(np.array([[0.0, 1.0], [0.0, 0.0]]), *modes)
    B = np.zeros(A.shape[0])
    B[1] = 1.0 / MASS
    B[3::2] = MODE_INPUT
    return A, B


def realise(num: np.ndarray, den: np.ndarray) -> StateSpaceMatrices:
    """Controllable canonical form of the proper transfer function num/den (scipy's tf2ss form)."""
    den = np.asarray(den, dtype=float)
    num = np.concatenate([np.zeros(den.size - len(num)), num]) / den[0]
    den = den / den[0]
    n = den.size - 1
    A = np.zeros((n, n))
    A[0] = -den[1:]
    A[1:, :-1] = np.eye(n - 1)
    B = np.eye(n, 1)
    return StateSpaceMatrices(A, B, (num[1:] - num[0] * den[1:])[None, :], num[:1, None])


def tustin(system: StateSpaceMatrices, dt: float) -> StateSpaceMatrices:
    """Bilinear (Tustin) discretisation at dt (scipy's cont2discrete 'bilinear')."""
    A, B, C, D = system
    ima = np.eye(A.shape[0]) - A * dt / 2
    Bd = np.linalg.solve(ima, B * dt)
    return StateSpaceMatrices(
        np.linalg.solve(ima, np.eye(A.shape[0]) + A * dt / 2),
        Bd,
        np.linalg.solve(ima.T, C.T).T,
        D + C @ Bd / 2,
    )


def controller_transfer_function() -> tuple[np.ndarray, np.ndarray]:
    """PI x lead x biproper second-order roll-off, unit loop gain at the crossover (4 states)."""
    wc = 2.0 * np.pi * CROSSOVER_HZ
    num = np.polymul(np.polymul([1.0, wc / 5], [3 / wc, 1.0]), [1 / (10 * wc) ** 2, 0.1 / wc, 1.0])
    den = np.polymul(
        np.polymul([1.0, 0.0], [1 / (3 * wc), 1.0]), [1 / (5 * wc) ** 2, 0.28 / wc, 1.0]
    )
    s = 1j * wc
    loop = np.polyval(num, s) / np.polyval(den, s) * ACTUATOR_GAIN / (MASS * s * s)
    return num / abs(loop), den


@dataclass(frozen=True)
class RepresentativeDesign:
    """Every number of the representative loop, shared by the diagram and the hand loop."""

    Ts: float
    plant_A: np.ndarray
    plant_B: np.ndarray
    plant_Ad: np.ndarray
    plant_Bd: np.ndarray
    controller: StateSpaceMatrices  # discrete at Ts
    actuator_gain: float = ACTUATOR_GAIN
    reference_amplitude: float = REFERENCE_AMPLITUDE
    reference_hz: float = REFERENCE_HZ


def representative_design(Ts: float = TS) -> RepresentativeDesign:
    """The plant, its ZOH at Ts, and the Tustin-discretised controller."""
    A, B = flexible_plant()
    Ad, Bd = zoh(A, B.reshape(-1, 1), Ts)
    controller = tustin(realise(*controller_transfer_function()), Ts)
    return RepresentativeDesign(Ts, A, B, Ad, Bd[:, 0].copy(), controller)


def frozen_spectral_radius(design: RepresentativeDesign, sweep: float) -> float:
    """Largest |eigenvalue| of the closed loop, the output row frozen at cos(SWEEP t) = sweep."""
    row = np.zeros(design.plant_A.shape[0])
    output_row(np.arccos(sweep) / SWEEP_RAD_S, row)
    Ac, Bc, Cc, Dc = design.controller
    b = design.actuator_gain * design.plant_Bd[:, None]
    closed = np.block(
        [[design.plant_Ad - Dc[0, 0] * b @ row[None, :], b @ Cc], [-Bc @ row[None, :], Ac]]
    )
    return float(np.max(np.abs(np.linalg.eigvals(closed))))


# --- the engine's diagram ------------------------------------------------------------------


def build_diagram(design: RepresentativeDesign) -> Diagram:
    """The closed loop as an engine diagram (the plant is this file's block)."""
    d = Diagram("representative")
    d.add(
        "reference", "sine", amplitude=design.reference_amplitude, frequency_hz=design.reference_hz
    )
    d.add("error", "sum", signs="+-")
    d.add("controller", "state_space", **design.controller._asdict())
    d.add("actuator", "gain", gain=design.actuator_gain)
    d.add(
        "plant", TimeVaryingOutputPlant(A=design.plant_A, B=design.plant_B, row_function=output_row)
    )
    for source, destination in (
        ("reference.y", "error.u1"),
        ("plant.y", "error.u2"),
        ("error.y", "controller.u"),
        ("controller.y", "actuator.u"),
        ("actuator.y", "plant.u"),
    ):
        d.connect(source, destination)
    return d


def build_system(design: RepresentativeDesign) -> System:
    """The compiled System of the representative loop, logging LOGGED."""
    return build_diagram(design).build(design.Ts, log=LOGGED)


# --- the same loop by hand -----------------------------------------------------------------


@numba.njit
def handwritten_loop(
    Ts: float,
    amplitude: float,
    frequency_hz: float,
    Ac: np.ndarray,
    Bc: np.ndarray,
    Cc: np.ndarray,
    Dc: np.ndarray,
    gain: float,
    Ad: np.ndarray,
    Bd: np.ndarray,
    error: np.ndarray,
    force: np.ndarray,
    output: np.ndarray,
) -> None:
    """The representative loop fused by hand, writing the logged signals into the arrays."""
    xc, work_c = np.zeros(Ac.shape[0]), np.zeros(Ac.shape[0])
    xp, work_p, row = np.zeros(Ad.shape[0]), np.zeros(Ad.shape[0]), np.zeros(Ad.shape[0])
    bc = np.ascontiguousarray(Bc[:, 0])
    for k in range(error.shape[0]):
        t = k * Ts
        # the library sine, bias + amplitude sin(2 pi f t + phase), with bias = phase = 0
        reference = 0.0 + amplitude * np.sin(2.0 * np.pi * frequency_hz * t + 0.0)
        output_row(t, row)
        y = dot(row, xp)
        e = reference - y
        f = gain * (dot(Cc[0], xc) + Dc[0, 0] * e)
        error[k], force[k], output[k] = e, f, y
        step_state(Ac, bc, xc, e, work_c)
        step_state(Ad, Bd, xp, f, work_p)


def run_handwritten(design: RepresentativeDesign, samples: int) -> dict[str, np.ndarray]:
    """Run the hand loop for `samples` samples; the logged signals by the engine's names."""
    logged = {name: np.empty(samples) for name in LOGGED}
    handwritten_loop(
        design.Ts,
        design.reference_amplitude,
        design.reference_hz,
        *design.controller,
        design.actuator_gain,
        design.plant_Ad,
        design.plant_Bd,
        *logged.values(),
    )
    return logged


# --- the same loop in python-control (optional dependency) --------------------------------


def python_control_loop(design: RepresentativeDesign) -> Any:
    """The closed loop as python-control interconnected discrete-time systems (input 'r')."""
    import control

    Ts, row = design.Ts, np.zeros(design.plant_A.shape[0])

    def plant_output(t: float, x: np.ndarray, u: np.ndarray, params: dict) -> np.ndarray:
        output_row(t, row)
        return np.array([row @ x])

    def plant_update(t: float, x: np.ndarray, u: np.ndarray, params: dict) -> np.ndarray:
        return design.plant_Ad @ x + design.plant_Bd * u[0]

    systems = [
        control.summing_junction(inputs=["r", "-y"], output="e", name="error"),
        control.ss(*design.controller, dt=Ts, inputs="e", outputs="v", name="controller"),
        control.ss(
            [], [], [], [[design.actuator_gain]], dt=Ts, inputs="v", outputs="f", name="actuator"
        ),
        control.nlsys(
            plant_update,
            plant_output,
            inputs="f",
            outputs="y",
            states=design.plant_A.shape[0],
            dt=Ts,
            name="plant",
        ),
    ]
    return control.interconnect(
        systems, inplist="r", outlist=["e", "f", "y"], inputs="r", outputs=["e", "f", "y"], dt=Ts
    )


def run_python_control(
    design: RepresentativeDesign, loop: Any, samples: int
) -> dict[str, np.ndarray]:
    """Simulate the python-control loop from rest; the logged signals by the engine's names."""
    import control

    t = np.arange(samples) * design.Ts
    reference = design.reference_amplitude * np.sin(2.0 * np.pi * design.reference_hz * t)
    response = control.input_output_response(loop, t, reference)
    return dict(zip(LOGGED, np.atleast_2d(response.outputs), strict=True))
