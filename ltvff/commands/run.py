"""`ltvff run`: one diagram, or one variant of it, into files; its metrics printed in nm."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from blocks import SimulationError
from ltvff.outputs import checked_folder
from ltvff.scenario import load_scenario

from .common import (
    EXIT_OK,
    add_out_arguments,
    add_python_argument,
    add_spec_arguments,
    engine_mode,
)

NAME = "run"
HELP = "run one diagram and write its results"


def add_arguments(sub: argparse.ArgumentParser) -> None:
    """The spec, the output folder, the variant, the recording and where it is streamed."""
    add_spec_arguments(sub)
    add_out_arguments(sub, "out/<scenario>, or out/<scenario>_<variant>")
    sub.add_argument("--variant", metavar="NAME", help="run variant NAME of the spec")
    sub.add_argument("--no-rerun", action="store_true", help="write no rerun recording")
    viewer = sub.add_mutually_exclusive_group()
    viewer.add_argument("--spawn", action="store_true", help="open a rerun viewer, stream to it")
    viewer.add_argument("--connect", metavar="URL", help="stream to a running rerun viewer at URL")
    add_python_argument(sub)


def run(args: argparse.Namespace) -> int:
    """Run one diagram, or one variant of it: spec.toml, results.npz, metrics.json (metrics
    printed in nm), recording.rrd and figures in a folder it may write to (ltvff.outputs)."""
    from ltvff.jobs import run_job, run_variant

    spec = load_scenario(args.spec, args.set)
    out = checked_folder(args.out or Path("out") / run_variant(spec, args.variant).spec.name)
    try:
        outcome = run_job(
            spec,
            out,
            mode=engine_mode(args),
            rerun=not args.no_rerun,
            spawn=args.spawn,
            connect=args.connect,
            variant=args.variant,
            force=args.force,
        )
    except SimulationError as exc:
        samples = exc.results.samples if exc.results is not None else 0
        print(
            f"partial results ({samples} samples) written to {out / 'results.npz'}", file=sys.stderr
        )
        raise
    assert outcome.system is not None and outcome.results is not None
    timing = outcome.results.metadata["timing"]
    samples = outcome.results.samples
    print(
        f"{spec.name}: {len(outcome.system.blocks)} blocks, {samples} samples at Ts = "
        f"{outcome.system.Ts:g} s; build {timing['build_s']:.2f} s, compile "
        f"{timing['compile_s']:.2f} s, run {timing['run_s']:.3f} s "
        f"({timing['run_s'] / max(samples, 1) * 1e9:.0f} ns/sample)"
    )
    for key, value in (outcome.metrics or {}).items():
        print(f"  {key} = {value * 1e9:.4g} nm")
    print("wrote " + ", ".join(str(path) for path in outcome.files))
    return EXIT_OK
