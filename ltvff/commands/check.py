"""`ltvff check`: a spec validated as run, compare and sweep do before running, nothing run."""

from __future__ import annotations

import argparse

from ltvff.scenario import load_scenario
from ltvff.study import check_scenario

from .common import EXIT_OK, add_spec_arguments

NAME = "check"
HELP = "validate a spec without running it"


def add_arguments(sub: argparse.ArgumentParser) -> None:
    """The spec and its overrides."""
    add_spec_arguments(sub)


def run(args: argparse.Namespace) -> int:
    """Validate a spec as run, compare and sweep do before running (building without
    compiling, running nothing) and say what was checked."""
    spec = load_scenario(args.spec, args.set)
    lines = check_scenario(spec)
    lines.append(f"output folder: out/{spec.name} (without --out)")  # a plain name, or refused
    if "learning" in spec.data:
        from ltvff.learning import check_learning
        from ltvff.settings import study_settings

        lines.append(check_learning(spec, study_settings(spec).feedforward))
    if "sweep" in spec.data:
        from ltvff.sweep.job import check_sweep

        lines.append(check_sweep(spec))
    print(f"{spec.source}: ok, {lines[0]}")
    for line in lines[1:]:
        print(f"  {line}")
    return EXIT_OK
