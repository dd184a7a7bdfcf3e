"""The `ltvff` command: run, check and list diagrams. Errors print one line, no traceback."""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from blocks import Block, LtvffError, SimulationError, Spec, block_types
from blocks.errors import printable
from blocks.memory import LIMIT_ENV, parse_size
from blocks.system import versions
from ltvff.metrics import METRIC_KEYS
from ltvff.study import check_scenario, load_scenario

if TYPE_CHECKING:
    from ltvff.sweep import SweepPlan
    from ltvff.sweep.executors import Executor

EXIT_OK, EXIT_USAGE, EXIT_BAD_INPUT, EXIT_NUMERICAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


def _output_folder(path: str | Path) -> Path:
    """The output folder, created now: a folder that cannot be made fails before the run."""
    folder = Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        message = f"cannot create the output folder {folder}: {exc.strerror}"
        raise LtvffError(message, "--out") from None
    return folder


def _mode(args: argparse.Namespace) -> str:
    """The engine mode --python asks for."""
    return "python" if args.python else "compiled"


def command_run(args: argparse.Namespace) -> int:
    """Run one diagram, or one variant of it: spec.toml, results.npz, metrics.json (metrics
    printed in nm), recording.rrd and figures in a folder it may write to (ltvff.outputs)."""
    from ltvff.jobs import run_job, run_variant

    spec = load_scenario(args.spec, args.set)
    out = _output_folder(args.out or Path("out") / run_variant(spec, args.variant).spec.name)
    try:
        outcome = run_job(
            spec,
            out,
            mode=_mode(args),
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


def command_compare(args: argparse.Namespace) -> int:
    """Run every variant the spec declares; spec.toml, comparison.json, comparison.md and
    figures in out/<scenario>_compare unless --out."""
    from ltvff.jobs import compare_job

    spec = load_scenario(args.spec, args.set)
    out = _output_folder(args.out or Path("out") / f"{spec.name}_compare")
    compare_job(spec, out, mode=_mode(args), force=args.force)
    print(f"wrote {out / 'comparison.json'}, {out / 'comparison.md'} and figures in {out}")
    return EXIT_OK


def _sweep_plan(spec: Spec, args: argparse.Namespace) -> SweepPlan:
    """The plan of `ltvff sweep`: the spec's [sweep] with the command line's on top."""
    from ltvff.sweep import parse_grid, parse_random, sweep_plan

    return sweep_plan(
        spec,
        [parse_grid(text) for text in args.grid],
        [parse_random(text) for text in args.random],
        samples=args.samples,
        seed=args.seed,
        variants=args.variant or args.variants,
        metric=args.metric,
    )


def _executor(args: argparse.Namespace) -> Executor:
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


def command_sweep(args: argparse.Namespace) -> int:
    """Many runs of one diagram over a grid, random draws or variants: runs.csv, runs.parquet,
    sweep.png; a restart with the same --out skips the runs already finished."""
    from ltvff.sweep import run_sweep

    spec = load_scenario(args.spec, args.set)
    plan = _sweep_plan(spec, args)
    out = _output_folder(args.out or Path("out") / f"{spec.name}_sweep")
    try:
        run_sweep(
            spec,
            plan,
            out,
            _executor(args),
            mode=_mode(args),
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


def command_check(args: argparse.Namespace) -> int:
    """Validate a spec as run, compare and sweep do before running (building without
    compiling, running nothing) and say what was checked."""
    spec = load_scenario(args.spec, args.set)
    lines = check_scenario(spec)
    lines.append(f"output folder: out/{spec.name} (without --out)")  # a plain name, or refused
    if "sweep" in spec.data:
        from ltvff.sweep.job import check_sweep

        lines.append(check_sweep(spec))
    print(f"{spec.source}: ok, {lines[0]}")
    for line in lines[1:]:
        print(f"  {line}")
    return EXIT_OK


def block_summary(cls: type[Block]) -> str:
    """The first paragraph of a block type's docstring on one line: a summary never cut short."""
    paragraph = (cls.__doc__ or "").strip().split("\n\n")[0]
    return " ".join(paragraph.split())


def _describe_ports(cls: type[Block]) -> str:
    try:
        block = cls()
    except LtvffError:
        return "    ports: depend on the parameters"
    ins = ", ".join(f"{p}[{w}]" for p, w in block.input_widths().items()) or "none"
    outs = ", ".join(f"{p}[{w}]" for p, w in block.output_widths().items()) or "none"
    return f"    inputs: {ins}; outputs: {outs} (with default parameters)"


def command_blocks(args: argparse.Namespace) -> int:
    """List the registered block types with parameters, defaults and ports."""
    types = block_types()
    chosen = args.names or list(types)
    for name in chosen:
        if name not in types:
            raise LtvffError(f"unknown block type {name!r}; known: {', '.join(types)}")
        cls = types[name]
        print(f"{name}: {block_summary(cls)}")
        for param_name, param in cls.declared_params().items():
            print(f"    {param_name}: {param.describe()}")
        print("    rate: integer >= 1 and <= 2^31, default 1: multiple of the base sample time")
        print(_describe_ports(cls))
    return EXIT_OK


def parser() -> argparse.ArgumentParser:
    """The argument parser of `ltvff`."""
    top = argparse.ArgumentParser(
        prog="ltvff", description="Discrete-time block diagrams for flexible motion systems."
    )
    top.add_argument("--version", action="version", version=f"ltvff {versions()['ltvff']}")
    commands = top.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def with_spec(sub: argparse.ArgumentParser) -> None:
        sub.add_argument(
            "spec",
            nargs="?",
            metavar="SPEC",
            help="TOML spec file, or the name of a shipped scenario (default: paper)",
        )
        sub.add_argument(
            "--set",
            action="append",
            default=[],
            metavar="KEY=VALUE",
            help="override a spec value by dotted key, e.g. sim.t_end=2",
        )
        sub.add_argument(
            "--memory-limit",
            metavar="SIZE",
            help=f"most memory a build and run may take, e.g. 64G (default: what is available; "
            f"also ${LIMIT_ENV})",
        )

    def add_out(sub: argparse.ArgumentParser, default: str) -> None:
        sub.add_argument("--out", metavar="DIR", help=f"output folder (default {default})")
        sub.add_argument(
            "--force",
            action="store_true",
            help="write into DIR even when it holds other results (default: refused, unless "
            "they are this command's of the same spec: then replaced)",
        )

    def add_python(sub: argparse.ArgumentParser) -> None:
        sub.add_argument(
            "--python",
            action="store_true",
            help="run the kernels uncompiled (debugging; same results, slower)",
        )

    run = commands.add_parser("run", help="run one diagram and write its results")
    with_spec(run)
    add_out(run, "out/<scenario>, or out/<scenario>_<variant>")
    run.add_argument("--variant", metavar="NAME", help="run variant NAME of the spec")
    run.add_argument("--no-rerun", action="store_true", help="write no rerun recording")
    viewer = run.add_mutually_exclusive_group()
    viewer.add_argument("--spawn", action="store_true", help="open a rerun viewer, stream to it")
    viewer.add_argument("--connect", metavar="URL", help="stream to a running rerun viewer at URL")
    add_python(run)
    run.set_defaults(handler=command_run)

    compare = commands.add_parser("compare", help="run and compare every variant of a spec")
    with_spec(compare)
    add_out(compare, "out/<scenario>_compare")
    add_python(compare)
    compare.set_defaults(handler=command_compare)

    sweep = commands.add_parser("sweep", help="run a diagram over a grid or random parameters")
    with_spec(sweep)
    sweep.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="a grid axis: TOML values, or LO:HI:N (LO:HI:N:log) evenly spaced",
    )
    sweep.add_argument(
        "--random",
        action="append",
        default=[],
        metavar="KEY=LO:HI",
        help="a random axis: uniform in [LO, HI]; LO:HI:log log-uniform, LO:HI:int integers",
    )
    sweep.add_argument("--samples", type=int, metavar="N", help="number of random draws")
    sweep.add_argument("--seed", type=int, metavar="S", help="seed of the random draws (0)")
    sweep.add_argument("--variants", action="store_true", help="every variant of the spec")
    sweep.add_argument(
        "--variant", action="append", default=[], metavar="NAME", help="this variant (repeatable)"
    )
    sweep.add_argument("--metric", choices=METRIC_KEYS, help="rank by this (scan_max_abs_e)")
    sweep.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="local processes (default: one per core; 0: in this process)",
    )
    sweep.add_argument(
        "--dask",
        metavar="ADDRESS",
        help="run on the Dask scheduler at ADDRESS, or 'local' for a LocalCluster",
    )
    add_out(sweep, "out/<scenario>_sweep")
    sweep.add_argument(
        "--save-results",
        action="store_true",
        help="also write each run's signals to DIR/results/KEY.npz (column 'results')",
    )
    add_python(sweep)
    sweep.set_defaults(handler=command_sweep)

    check = commands.add_parser("check", help="validate a spec without running it")
    with_spec(check)
    check.set_defaults(handler=command_check)

    listing = commands.add_parser("blocks", help="list block types, parameters and ports")
    listing.add_argument("names", nargs="*", metavar="TYPE", help="only these types")
    listing.set_defaults(handler=command_blocks)
    return top


def _one_line_warning(
    message: Warning | str, category: type[Warning], *_where: object, **_options: object
) -> str:
    """A warning as the command prints it: 'ltvff: warning: ...', without Python's file:line
    and source line."""
    return f"ltvff: warning: {printable(str(message))}\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    args = parser().parse_args(argv)
    os.environ.setdefault("RUST_LOG", "off")  # rerun's log lines: its failures are reported here
    warnings.formatwarning = _one_line_warning
    try:
        if getattr(args, "memory_limit", None) is not None:
            parse_size(args.memory_limit, "--memory-limit")
            os.environ[LIMIT_ENV] = args.memory_limit  # sweep workers inherit it
        with warnings.catch_warnings():
            warnings.simplefilter("once")  # the same warning from each variant's build: once
            return args.handler(args)
    except SimulationError as exc:
        print(f"ltvff: run stopped: {exc}", file=sys.stderr)
        return EXIT_NUMERICAL
    except LtvffError as exc:
        print(f"ltvff: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("ltvff: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as exc:  # a file that cannot be read or written (disk full, permissions)
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"ltvff: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
