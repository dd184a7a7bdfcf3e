"""ff_optimal: the norm-optimal feedforward of the closed loop, the bound of every other design.

At build the block takes the diagram it is in, puts a modal beam with its own model parameters
in place of the simulated plant and a zero source in its own place, lifts that model's closed
loop from its force to the error signal (blocks.linearize), and solves for the force that
minimises ||e||^2 + input_weight ||u||^2 + rate_weight ||u[k] - u[k-1]||^2 over the run
(controllers.optimal). The kernel plays it back, sample by sample. With a model equal to the
plant the sampled error is driven to rounding level; with a wrong model it shows what a
perfect optimiser of the wrong model gets.
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np

from blocks import Block, BuildError, Param, System, Wiring, kernel, register
from blocks.flatten import with_blocks
from blocks.library.sources import Constant
from blocks.linearize import LiftedMap
from controllers.optimal import Weights, optimal_input
from plants.beam_blocks import BeamBlock, DampedBeamParams
from plants.modes_blocks import ModalBeam

METHODS = ("riccati", "dense")
STRUCTURE_OF_PLANT = ("sensors", "display_points")  # copied to the model: the output widths


def modal_model(values: Mapping[str, Any], plant: Block | None) -> ModalBeam:
    """A modal beam of these parameter values, with the outputs of `plant` (its sensors and
    display points) unless the values give them, when it is a beam: the diagram's wires fit."""
    if isinstance(plant, BeamBlock):
        values = {name: plant.parameters[name] for name in STRUCTURE_OF_PLANT} | dict(values)
    return ModalBeam(**values)


def closed_loop_model(
    wiring: Wiring, plant: str, model: Block, input_path: str, error: str
) -> LiftedMap:
    """The lifted closed loop of the diagram of `wiring` with `model` in place of `plant` and a
    zero source at `input_path`, from that source's output to the signal `error`: e = e0 + J u."""
    if wiring.t_end is None:
        raise BuildError(
            "the optimal force is computed over the run: give the run's length", "sim.t_end", True
        )
    _check_takes_place(wiring.blocks[plant], plant, model)
    width = sum(wiring.blocks[input_path].output_widths().values())
    zero = Constant(value=np.zeros(width) if width > 1 else 0.0)
    flat = with_blocks(wiring.flat, {plant: model, input_path: zero}, f"{wiring.flat.name} model")
    with warnings.catch_warnings():  # the model's own build repeats the diagram's warnings
        warnings.simplefilter("ignore")
        system = System(flat, wiring.Ts, mode="python", t_end=wiring.t_end)
    if error not in system.signals:
        raise BuildError(
            f"no signal {error!r} in the diagram; signals: {', '.join(system.signals)}", "error"
        )
    return system.lifted(f"{input_path}.y", error, compiled=True)


def _check_takes_place(plant: Block, path: str, model: Block) -> None:
    """The model must have the plant's input ports, to be wired where the plant is."""
    have, take = sorted(plant.input_widths()), sorted(model.input_widths())
    if have != take:
        raise BuildError(
            f"the model, a {model.type_name}, takes inputs {', '.join(take)}; {path} (a "
            f"{plant.type_name or type(plant).__name__}) has {', '.join(have) or 'none'}: the "
            "model of a beam plant takes its place",
            "plant",
        )


@register
class OptimalFeedforward(DampedBeamParams):
    """u* = argmin ||e||^2 + input_weight ||u||^2 + rate_weight ||delta u||^2 over the run, for
    the closed loop of this diagram with a modal beam of these parameters as the plant.

    Its ref and poi inputs are there to take any feedforward block's place; it reads neither.
    After the run's horizon (sim.t_end) it gives 0.
    """

    type_name = "ff_optimal"
    inputs = {"ref": 5, "poi": 3}
    outputs = {"u": 1}
    feedthrough = {"u": ()}
    affine = True
    n_modes = Param(5, "flexible modes of the model", kind="integer", minimum=1, maximum=1000)
    plant = Param("plant", "the simulated plant, which the model replaces", kind="text")
    error = Param("err.y", "the signal whose squares are minimised", kind="text")
    input_weight = Param(
        1e-20, "weight on u^2 against e^2 [m^2/N^2]: 1e-20 prices 1 N as 0.1 nm", minimum=0.0
    )
    rate_weight = Param(0.0, "weight on (u[k] - u[k-1])^2 against e^2 [m^2/N^2]", minimum=0.0)
    method = Param(
        "riccati",
        "riccati: the LTV Riccati recursion, any length; dense: the normal equations of the "
        "K x K lifted map, O(K^3)",
        kind="choice",
        choices=METHODS,
    )
    _force: np.ndarray | None = None

    def check(self) -> None:
        if self.input_weight == 0.0 and self.rate_weight == 0.0:
            raise BuildError(
                "input_weight or rate_weight must be > 0: the last sample's force reaches no "
                "error of the run, so without a weight the optimum is not unique",
                "input_weight",
            )

    def bind(self, wiring: Wiring) -> OptimalFeedforward:
        """A copy that holds the optimal force of this run."""
        if self.rate != 1:
            raise BuildError(
                "the optimal force is computed per base sample: rate must be 1", "rate"
            )
        if self.plant not in wiring.blocks:
            blocks = ", ".join(wiring.blocks)
            raise BuildError(f"no block {self.plant!r} in the diagram; blocks: {blocks}", "plant")
        beam = {name: self.parameters[name] for name in DampedBeamParams.declared_params()}
        model = modal_model(beam | {"n_modes": self.n_modes}, wiring.blocks[self.plant])
        lifted = closed_loop_model(wiring, self.plant, model, wiring.path, self.error)
        bound = copy.copy(self)
        weights = Weights(self.input_weight, self.rate_weight)
        bound._force = optimal_input(lifted, weights, self.method)
        return bound

    def force(self) -> np.ndarray:
        """The force [N] per sample of the run, computed when the diagram was built."""
        if self._force is None:
            raise BuildError("ff_optimal computes its force when its diagram is built", "plant")
        return self._force

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        return {"force": self.force(), "dt": np.array([dt])}

    @kernel
    def output(t, p, x, u, y):
        k = int(np.rint(t / p.dt[0]))
        y.u[0] = p.force[k] if k < p.force.shape[0] else 0.0
