"""What the commands share: exit codes, the spec, output and engine options, the output folder."""

from __future__ import annotations

import argparse

from blocks.memory import LIMIT_ENV

EXIT_OK, EXIT_USAGE, EXIT_BAD_INPUT, EXIT_NUMERICAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


def add_spec_arguments(sub: argparse.ArgumentParser) -> None:
    """SPEC, --set and --memory-limit: what a command that reads a spec takes."""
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


def add_out_arguments(sub: argparse.ArgumentParser, default: str) -> None:
    """--out DIR (its default folder said in the help) and --force."""
    sub.add_argument("--out", metavar="DIR", help=f"output folder (default {default})")
    sub.add_argument(
        "--force",
        action="store_true",
        help="write into DIR even when it holds other results (default: refused, unless "
        "they are this command's of the same spec: then replaced)",
    )


def add_python_argument(sub: argparse.ArgumentParser) -> None:
    """--python: the engine's uncompiled mode."""
    sub.add_argument(
        "--python",
        action="store_true",
        help="run the kernels uncompiled (debugging; same results, slower)",
    )


def engine_mode(args: argparse.Namespace) -> str:
    """The engine mode --python asks for."""
    return "python" if args.python else "compiled"
