"""The `ltvff` command: run, check and list diagrams. Errors print one line, no traceback.

Each command lives in ltvff.commands (its arguments beside its handler); this module
assembles them, and owns the warning format, the error handling and the exit codes.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import os
import select
import signal
import sys
import threading
import warnings
from collections.abc import Sequence
from typing import NoReturn

from blocks import LtvffError, SimulationError
from blocks.deprecation import moved_names
from blocks.errors import printable
from blocks.memory import LIMIT_ENV, parse_size
from blocks.system import versions
from ltvff.commands import COMMANDS
from ltvff.commands.common import (
    EXIT_BAD_INPUT,
    EXIT_INTERRUPTED,
    EXIT_NUMERICAL,
    EXIT_OK,
    EXIT_USAGE,
)

EXIT_STDOUT_GONE = 128 + signal.SIGPIPE
"""Standard output's reader gone (`ltvff run | head`): the code of a process SIGPIPE ended, as a
shell reports it (the command stops quietly, its files written as far as it got)."""

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_INTERRUPTED",
    "EXIT_NUMERICAL",
    "EXIT_OK",
    "EXIT_STDOUT_GONE",
    "EXIT_USAGE",
    "console",
    "main",
    "parser",
]

__getattr__ = moved_names(
    __name__,
    {
        "command_run": "ltvff.commands.run:run",
        "command_compare": "ltvff.commands.compare:run",
        "command_sweep": "ltvff.commands.sweep:run",
        "command_check": "ltvff.commands.check:run",
        "command_blocks": "ltvff.commands.blocks:run",
        "block_summary": "ltvff.commands.blocks:block_summary",
    },
)


def parser() -> argparse.ArgumentParser:
    """The argument parser of `ltvff`: a subparser per command of ltvff.commands."""
    top = argparse.ArgumentParser(
        prog="ltvff", description="Discrete-time block diagrams for flexible motion systems."
    )
    top.add_argument("--version", action="version", version=f"ltvff {versions()['ltvff']}")
    commands = top.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        sub = commands.add_parser(command.NAME, help=command.HELP)
        command.add_arguments(sub)
        sub.set_defaults(handler=command.run)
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
    except BrokenPipeError as exc:
        if not _stdout_gone():
            print(f"ltvff: error: {exc.strerror or exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        _discard_stdout()  # what is left to print, and the final flush
        return EXIT_STDOUT_GONE
    except OSError as exc:  # a file that cannot be read or written (disk full, permissions)
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"ltvff: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


def _stdout_gone() -> bool:
    """Whether no one reads standard output any more (`ltvff run | head` after head ends)."""
    try:
        watch = select.poll()
        watch.register(sys.stdout.fileno(), select.POLLOUT)
        return any(events & select.POLLERR for _, events in watch.poll(0))
    except (OSError, ValueError, AttributeError):  # no such stream, or no poll here
        return False


def _discard_stdout() -> None:
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)


def console() -> NoReturn:
    """The `ltvff` console script: main(), then leave without the interpreter's teardown."""
    leave(main())


def leave(code: int) -> NoReturn:
    """Exit with `code` at once (exit_now); while another thread runs, the ordinary exit,
    which waits for it."""
    if threading.active_count() > 1:
        sys.exit(code)
    exit_now(code)


def exit_now(code: int) -> NoReturn:
    """Exit with `code` without the interpreter's teardown: the exit handlers run and the output
    is flushed, but the modules are not freed one by one (0.3-0.4 s after a run, most of it
    numba's compiled code), which nothing of a finished command needs: its files are written
    and closed."""
    atexit._run_exitfuncs()  # what the ordinary exit runs first: workers stopped, logs flushed
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):  # a closed pipe (`ltvff ... | head`)
            stream.flush()
    os._exit(code)


if __name__ == "__main__":
    console()
