"""`ltvff bode`: a diagram linearized at some times (System.linearize), its Bode plots, and with
--loop the loop gain at a signal and its margins; bode.json and bode.png (ltvff.loop_bode)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from blocks import BuildError, Spec, System
from blocks.linearize import LinearModel
from blocks.sampling import seconds
from ltvff.metrics import write_json
from ltvff.scenario import load_scenario
from ltvff.settings import study_settings
from ltvff.study import scan_interval

if TYPE_CHECKING:
    from ltvff.loop_bode import Margins

from ltvff.outputs import checked_folder

from .common import EXIT_OK, add_python_argument, add_spec_arguments, engine_mode

NAME = "bode"
HELP = "linearize a diagram at some times: Bode plots, a loop's margins"


def add_arguments(sub: argparse.ArgumentParser) -> None:
    """The spec, what to linearize (inputs and outputs, or a loop), when, and where to write."""
    add_spec_arguments(sub)
    sub.add_argument(
        "--input",
        action="append",
        default=[],
        metavar="NAME",
        help="an input port BLOCK.PORT, or a signal, perturbed (repeat for more)",
    )
    sub.add_argument(
        "--output", action="append", default=[], metavar="NAME", help="a signal read (repeat)"
    )
    sub.add_argument(
        "--loop",
        metavar="SIGNAL",
        help="the loop gain L at SIGNAL and its margins, from its sensitivity (1 + L)^-1 "
        "(SIGNAL perturbed and read); instead of --input and --output",
    )
    sub.add_argument(
        "--at",
        action="append",
        type=float,
        default=[],
        metavar="T",
        help="linearize at time T [s] (repeat; default: the start, the middle of the scanning "
        "interval or of the run, and the last sample)",
    )
    sub.add_argument("--out", metavar="DIR", help="output folder (default out/<scenario>_bode)")
    add_python_argument(sub)


def run(args: argparse.Namespace) -> int:
    """Linearize the diagram at each time, print a line per time, write bode.json and bode.png
    into the output folder (beside other commands' results: only these two files replaced)."""
    from ltvff.loop_bode import bode_document, frequencies_hz, loop_margins  # scipy.signal

    inputs, outputs = _names(args)
    given = [seconds(t, "--at", positive=False) for t in args.at]
    spec = load_scenario(args.spec, args.set)
    out = checked_folder(args.out or Path("out") / f"{spec.name}_bode")
    system = spec.build(mode=engine_mode(args))
    times = given or default_times(spec, system)
    models = [_linearized(system, inputs, outputs, t, args.loop) for t in times]
    margins = [loop_margins(model) for model in models] if args.loop else None
    for i, model in enumerate(models):
        print(_summary(model, margins[i] if margins else None))
    freqs = frequencies_hz(system.Ts)
    document = bode_document(spec.name, models, freqs, margins)
    files = [write_json(out / "bode.json", document), _figure(document, out / "bode.png")]
    print("wrote " + ", ".join(str(path) for path in files))
    return EXIT_OK


def _names(args: argparse.Namespace) -> tuple[list[str], list[str]]:
    """The inputs and outputs to linearize between: --loop's signal both, or as given."""
    if args.loop is not None:
        if args.input or args.output:
            raise BuildError("a loop is perturbed and read at its signal: drop --input, --output")
        return [args.loop], [args.loop]
    for flag, given in (("--input", args.input), ("--output", args.output)):
        if not given:
            raise BuildError("give at least one, or --loop SIGNAL", flag)
    return args.input, args.output


def default_times(spec: Spec, system: System) -> list[float]:
    """The start, the middle of the scanning interval (for a study that has one; else of the
    run) and the last sample; the start alone for a system without t_end."""
    if system.t_end is None:
        return [0.0]
    last = (system.samples_for(system.t_end) - 1) * system.Ts
    settings = study_settings(spec)
    scanned = settings.scan_interval is not None or settings.setpoint is not None
    if settings.declared and scanned:
        middle = sum(scan_interval(settings, system)) / 2.0
    else:
        middle = last / 2.0
    return sorted({0.0, middle, last})


def _linearized(
    system: System, inputs: list[str], outputs: list[str], t: float, loop: str | None
) -> LinearModel:
    """The model at t; an unknown name is refused keyed by the option that gave it."""
    try:
        return system.linearize(inputs, outputs, t=t)
    except BuildError as exc:
        flags = {"inputs": "--input", "outputs": "--output"}
        if exc.key not in flags:
            raise
        raise BuildError(exc.message, "--loop" if loop else flags[exc.key]) from None


def _summary(model: LinearModel, margins: Margins | None) -> str:
    """One line per time: the model's states, how exact, and the loop's margins."""
    how = "exact" if model.exact else "finite-difference Jacobian"
    line = f"t = {model.t:.6g} s: {len(model.states)} states, {how}"
    return f"{line}; {margins.summary()}" if margins else line


def _figure(document: dict[str, Any], path: Path) -> Path:
    """bode.png of a bode.json document: the loop gain with --loop, else each pair's map."""
    from ltvff.figures import linearized_bode, save

    models = document["models"]
    loop = "margins" in document
    responses = [model["loop_gain"] if loop else model for model in models]
    magnitude, phase = (np.array([r[key] for r in responses]) for key in ("magnitude", "phase_deg"))
    if loop:
        title = f"{document['scenario']}: loop gain L at {document['loop']}"
    else:
        pairs = [f"{a} -> {b}" for b in document["outputs"] for a in document["inputs"]]
        title = f"{document['scenario']}: {pairs[0] if len(pairs) == 1 else 'linearized'}"
    figure = linearized_bode(
        np.array(models[0]["frequency_hz"]),
        [model["t"] for model in models],
        magnitude,
        phase,
        document["inputs"],
        document["outputs"],
        title,
        loop,
    )
    return save(figure, path)
