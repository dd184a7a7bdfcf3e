"""`ltvff compare`: every variant of a spec run and measured, side by side."""

from __future__ import annotations

import argparse
from pathlib import Path

from ltvff.outputs import checked_folder
from ltvff.scenario import load_scenario

from .common import (
    EXIT_OK,
    add_out_arguments,
    add_python_argument,
    add_spec_arguments,
    engine_mode,
)

NAME = "compare"
HELP = "run and compare every variant of a spec"


def add_arguments(sub: argparse.ArgumentParser) -> None:
    """The spec, the output folder and the engine mode."""
    add_spec_arguments(sub)
    add_out_arguments(sub, "out/<scenario>_compare")
    add_python_argument(sub)


def run(args: argparse.Namespace) -> int:
    """Run every variant the spec declares; spec.toml, comparison.json, comparison.md and
    figures in out/<scenario>_compare unless --out."""
    from ltvff.jobs import compare_job

    spec = load_scenario(args.spec, args.set)
    out = checked_folder(args.out or Path("out") / f"{spec.name}_compare")
    compare_job(spec, out, mode=engine_mode(args), force=args.force)
    print(f"wrote {out / 'comparison.json'}, {out / 'comparison.md'} and figures in {out}")
    return EXIT_OK
