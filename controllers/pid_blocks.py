"""The feedback block: PID with lead and second-order low-pass, Tustin at the block's rate.

Set by loop shaping around a crossover (controllers.pid.loop_shaped_pid, docs/model.md section 6.2)
or by explicit parallel gains. At build it warns when the loop it closes around a beam plant of the
diagram (a plants.lti.FrozenBeamPlant) is unstable with the POI frozen at some r_p on its path
(controllers.margins): a few positions only, so the check stays cheap enough for every build.
"""

from __future__ import annotations

import warnings

import numpy as np

from blocks import Block, BuildError, Param, Wiring, kernel, register
from blocks.kernels import state_space_output, state_space_update
from blocks.memory import FLOAT_BYTES, require
from controllers.margins import unstable_positions
from controllers.pid import DiscreteStateSpace, PIDGains, loop_shaped_pid, transfer_function, tustin
from controllers.poi_blocks import PoiSource
from plants.lti import FrozenBeamPlant
from plants.parameters import TABLE_I

GAINS = ("kp", "ki", "kd")  # any of them given: explicit gains, else loop shaping
FILTERS = ("derivative_pole", "lowpass")  # the explicit PID's corners
SHAPING = ("crossover_hz", "lead_ratio", "integrator_ratio", "lowpass_ratio", "mass")
FROZEN_POSITIONS = 5  # r_p values checked, spread over the POI's range
CHECK_MATRICES = 16  # dense state-matrix copies the check holds at once (expm, eigvals)
RANGE_SAMPLES = 401  # samples of a POI trajectory to find its range


class LoopStabilityWarning(UserWarning):
    """The feedback loop is unstable with the plant frozen at some POI position."""


@register
class PID(Block):
    """u = C(z) e: PID with lead and low-pass (controllers.pid), Tustin at the block's rate.

    Loop shaping unless a gain is given. Explicit gains replace it: any of kp, ki, kd (absent:
    0, so kp alone is a P, kp and kd a PD), derivative_pole required with kd (kd s alone is
    improper), lowpass optional (absent: no low-pass). The order of C(s), hence the state,
    follows: 1 for ki, 1 for kd, 2 for the low-pass. A loop-shaping value other than its
    default, or a corner without its term, is refused with explicit gains: it would be unused.
    """

    affine = True

    type_name = "pid"
    crossover_hz = Param(100.0, "loop shaping: crossover frequency [Hz]", positive=True)
    lead_ratio = Param(
        3.0, "loop shaping: lead zero at crossover/ratio, pole at crossover*ratio", positive=True
    )
    integrator_ratio = Param(
        10.0, "loop shaping: integrator zero at crossover/ratio", positive=True
    )
    lowpass_ratio = Param(6.0, "loop shaping: low-pass at crossover*ratio", positive=True)
    lowpass_damping = Param(0.7, "damping of the second-order low-pass", positive=True)
    mass = Param(
        TABLE_I.mass,
        "loop shaping: rigid-body mass, for unit loop gain at crossover",
        positive=True,
    )
    # Giving or leaving out a gain or corner may change the order of C(s), hence the shapes of
    # A, B, C, D: set_param refuses such a change (rebuild), a new value of the same order runs.
    kp = Param(
        doc="explicit proportional gain [N/m]; empty: 0, or loop shaping if no gain",
        optional=True,
    )
    ki = Param(
        doc="explicit integral gain [N/(m s)]; empty: 0, or loop shaping if no gain",
        optional=True,
    )
    kd = Param(
        doc="explicit derivative gain [N s/m]; empty: 0, or loop shaping if no gain",
        optional=True,
    )
    derivative_pole = Param(
        doc="explicit derivative filter pole [rad/s]; needed with kd",
        optional=True,
        positive=True,
    )
    lowpass = Param(
        doc="explicit low-pass frequency [rad/s]; empty: no low-pass",
        optional=True,
        positive=True,
    )
    prewarp_hz = Param(
        doc="Tustin prewarped to be exact at this frequency [Hz]; empty: none",
        optional=True,
        positive=True,
    )
    inputs = {"e": 1}
    outputs = {"u": 1}
    feedthrough = {"u": ("e",)}  # the bilinear map of a strictly proper C(s) has D != 0

    def gains(self) -> PIDGains:
        """The parallel gains: explicit when a gain is given, else from the loop shaping."""
        given = {
            name: float(value)
            for name in (*GAINS, *FILTERS)
            if (value := self.parameters[name]) is not None
        }
        self._check_unused(given)
        try:
            if given:
                return PIDGains(**given, lowpass_damping=float(self.lowpass_damping))
            return loop_shaped_pid(
                float(self.mass),
                float(self.crossover_hz),
                float(self.lead_ratio),
                float(self.integrator_ratio),
                float(self.lowpass_ratio),
                float(self.lowpass_damping),
            )
        except ValueError as exc:
            raise BuildError(str(exc), str(exc).split()[0]) from None

    def _check_unused(self, given: dict[str, float]) -> None:
        """BuildError naming a given value the chosen form (explicit or loop shaping) ignores."""
        if not given:
            return
        if not any(name in given for name in GAINS):
            raise BuildError("sets explicit gains: give kp, ki or kd too", next(iter(given)))
        for name in SHAPING:
            if float(self.parameters[name]) != float(self.declared_params()[name].default):
                raise BuildError("is a loop-shaping parameter, unused with explicit gains", name)
        if "derivative_pole" in given and not given.get("kd"):
            raise BuildError(
                "filters the derivative: unused without a non-zero kd", "derivative_pole"
            )
        default_damping = float(self.declared_params()["lowpass_damping"].default)
        if "lowpass" not in given and float(self.lowpass_damping) != default_damping:
            raise BuildError("damps the low-pass: unused without lowpass", "lowpass_damping")

    def discretised(self, dt: float) -> DiscreteStateSpace:
        """The controller at sample time dt (Tustin, prewarped if asked)."""
        try:
            prewarp = None if self.prewarp_hz is None else float(self.prewarp_hz)
            return tustin(self.gains(), dt, prewarp)
        except ValueError as exc:
            raise BuildError(str(exc), "prewarp_hz") from None

    def check(self) -> None:
        self.gains()

    def n_states(self) -> int:
        return len(transfer_function(self.gains())[1]) - 1

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        A, B, C, D = (np.ascontiguousarray(M, dtype=np.float64) for M in self.discretised(dt))
        return {"A": A, "B": B, "C": C, "D": D, "work": np.zeros(A.shape[0])}

    @kernel
    def output(t, p, x, u, y):
        state_space_output(p.C, p.D, x, u.e, y.u)

    @kernel
    def update(t, p, x, u):
        state_space_update(p.A, p.B, x, u.e, p.work)

    def bind(self, wiring: Wiring) -> PID:
        """Itself; warns when the loop is unstable with a beam plant of the diagram frozen at
        some r_p."""
        dt = self.rate * wiring.Ts
        controller = self.discretised(dt)
        lo, hi = _poi_range(wiring)
        for path, plant in wiring.blocks.items():
            if not isinstance(plant, FrozenBeamPlant):
                continue
            params, n_modes = plant.frozen_model()
            order = 2 + 2 * n_modes + controller.A.shape[0]
            require(
                CHECK_MATRICES * order**2 * FLOAT_BYTES,
                f"{path}.n_modes",
                f"{wiring.path}: checking the sampled loop around {path} ({order} states)",
                rooted=True,
            )
            positions = np.linspace(max(lo, 0.0), min(hi, params.L), FROZEN_POSITIONS)
            unstable = unstable_positions(params, controller, dt, positions, n_modes)
            if unstable:
                shown = ", ".join(f"{r:.4g}" for r in unstable)
                warnings.warn(
                    f"{wiring.path}: the feedback loop around {path} is unstable with the POI "
                    f"frozen at r_p = {shown} m (of {FROZEN_POSITIONS} positions checked over "
                    f"[{positions[0]:.4g}, {positions[-1]:.4g}] m); see controllers.margins",
                    LoopStabilityWarning,
                    stacklevel=2,
                )
        return self


def _poi_range(wiring: Wiring) -> tuple[float, float]:
    """(min, max) of r_p over the diagram's POI blocks over the run; unbounded if there are none."""
    samples = [
        block.trajectory(np.linspace(0.0, wiring.t_end or block.default_span(), RANGE_SAMPLES))
        for block in wiring.blocks.values()
        if isinstance(block, PoiSource)
    ]
    if not samples:
        return -np.inf, np.inf
    every = np.concatenate(samples)
    return float(every.min()), float(every.max())
