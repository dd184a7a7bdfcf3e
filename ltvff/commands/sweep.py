"""`ltvff sweep`: many runs of one diagram over a grid, random draws or variants."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from blocks import LtvffError, Spec
from ltvff.metrics import METRIC_KEYS
from ltvff.outputs import checked_folder
from ltvff.scenario import load_scenario

from .common import (
    EXIT_OK,
    add_out_arguments,
    add_python_argument,
    add_spec_arguments,
    engine_mode,
)

if TYPE_CHECKING:
    from ltvff.sweep import SweepPlan
    from ltvff.sweep.executors import Executor

NAME = "sweep"
HELP = "run a diagram over a grid or random parameters"


def add_arguments(sub: argparse.ArgumentParser) -> None:
    """The spec, the axes and draws, the variants, the ranking, where the runs execute, the
    output folder and what it keeps."""
    add_spec_arguments(sub)
    sub.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="a grid axis: TOML values, or LO:HI:N (LO:HI:N:log) evenly spaced",
    )
    sub.add_argument(
        "--random",
        action="append",
        default=[],
        metavar="KEY=LO:HI",
        help="a random axis: uniform in [LO, HI]; LO:HI:log log-uniform, LO:HI:int integers",
    )
    sub.add_argument("--samples", type=int, metavar="N", help="number of random draws")
    sub.add_argument("--seed", type=int, metavar="S", help="seed of the random draws (0)")
    sub.add_argument("--variants", action="store_true", help="every variant of the spec")
    sub.add_argument(
        "--variant", action="append", default=[], metavar="NAME", help="this variant (repeatable)"
    )
    sub.add_argument("--metric", choices=METRIC_KEYS, help="rank by this (scan_max_abs_e)")
    sub.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="local processes (default: one per core; 0: in this process)",
    )
    sub.add_argument(
        "--dask",
        metavar="ADDRESS",
        help="run on the Dask scheduler at ADDRESS, or 'local' for a LocalCluster",
    )
    add_out_arguments(sub, "out/<scenario>_sweep")
    sub.add_argument(
        "--save-results",
        action="store_true",
        help="also write each run's signals to DIR/results/KEY.npz (column 'results')",
    )
    add_python_argument(sub)


def sweep_plan(spec: Spec, args: argparse.Namespace) -> SweepPlan:
    """The plan of `ltvff sweep`: the spec's [sweep] with the command line's on top."""
    from ltvff.sweep import parse_grid, parse_random
    from ltvff.sweep import sweep_plan as plan_of

    return plan_of(
        spec,
        [parse_grid(text) for text in args.grid],
        [parse_random(text) for text in args.random],
        samples=args.samples,
        seed=args.seed,
        variants=args.variant or args.variants,
        metric=args.metric,
    )


def executor(args: argparse.Namespace) -> Executor:
    """Where the runs execute: a Dask cluster, this process, or local processes."""
    from ltvff.sweep import Dask, InProcess, Processes

    if args.dask is not None:
        if args.workers is not None and args.dask != "local":
            raise LtvffError(
                "a Dask cluster has its own workers; --workers goes with --dask local", "--workers"
            )
        return Dask(args.dask, args.workers)
    if args.workers == 0:
        return InProcess()
    return Processes(args.workers)


def run(args: argparse.Namespace) -> int:
    """Many runs of one diagram over a grid, random draws or variants: runs.csv, runs.parquet,
    sweep.png; a restart with the same --out skips the runs already finished."""
    from ltvff.sweep import run_sweep

    spec = load_scenario(args.spec, args.set)
    plan = sweep_plan(spec, args)
    out = checked_folder(args.out or Path("out") / f"{spec.name}_sweep")
    try:
        run_sweep(
            spec,
            plan,
            out,
            executor(args),
            mode=engine_mode(args),
            save_results=args.save_results,
            force=args.force,
        )
    except KeyboardInterrupt:
        print(
            f"ltvff: sweep interrupted; finished runs are in {out}: the same command resumes",
            file=sys.stderr,
        )
        raise
    return EXIT_OK
