"""`ltvff serve`: start, stop or describe the warm server of this environment (docs/server.md),
which runs the commands of the `ltvff` console script faster, exactly as they run without it."""

from __future__ import annotations

import argparse
import math
import os
import select
import time

from blocks import LtvffError
from ltvff.console import STARTING_ENVIRONMENT
from ltvff.server_client import ask
from ltvff.server_files import (
    DEFAULT_IDLE_S,
    ServerFiles,
    UnsafeFolder,
    checked_folder,
    found_server,
)
from ltvff.server_snapshot import unusable

from .common import EXIT_OK

NAME = "serve"
HELP = "keep a warm process that runs the commands of this environment faster"
STOP_WAIT_S = 10.0  # for a server with no command running to end after --stop


def add_arguments(sub: argparse.ArgumentParser) -> None:
    """What to do (start by default, --stop, --status, --foreground) and the idle timeout."""
    action = sub.add_mutually_exclusive_group()
    action.add_argument("--stop", action="store_true", help="stop the server of this environment")
    action.add_argument("--status", action="store_true", help="say whether one runs, and since")
    action.add_argument(
        "--foreground", action="store_true", help="serve in this process (debugging), not detached"
    )
    sub.add_argument(
        "--idle-timeout",
        type=float,
        default=DEFAULT_IDLE_S,
        metavar="SECONDS",
        help=f"stop after this long without a command (default {DEFAULT_IDLE_S:g})",
    )


def run(args: argparse.Namespace) -> int:
    """Start the server in the background (or in this process), stop it, or describe it."""
    if not (math.isfinite(args.idle_timeout) and args.idle_timeout > 0):
        raise LtvffError(
            f"must be a positive number of seconds, got {args.idle_timeout:g}", "--idle-timeout"
        )
    files = _files(create=not (args.stop or args.status))
    if args.status:
        print(_status(files))
    elif args.stop:
        print(_stop(files))
    else:
        _start(files, args.idle_timeout, args.foreground)
    return EXIT_OK


def _files(create: bool) -> ServerFiles | None:
    """The server's files in its checked folder; None when the folder is missing."""
    try:
        folder = checked_folder(create)
    except UnsafeFolder as exc:
        raise LtvffError(str(exc)) from None
    return None if folder is None else ServerFiles(folder)


def _status(files: ServerFiles | None) -> str:
    found = found_server() if files is not None else None
    facts = ask(found[0], ("status",)) if found is not None else None
    if found is None or facts is None or facts[0] != "status":
        return "ltvff: no server runs for this environment"
    about = facts[1]
    since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(about["started"]))
    line = (
        f"ltvff: server pid {about['pid']} at {about['socket']}, running since {since}, "
        f"{about['served']} {_commands(about['served'])} served ({len(about['running'])} running), "
        f"stops after "
        f"{about['idle_s']:g} s idle"
    )
    verdict = unusable(found[1]["snapshot"], STARTING_ENVIRONMENT)
    return line if verdict is None else f"{line}; not used here: {verdict[0]}"


def _commands(count: int) -> str:
    return "command" if count == 1 else "commands"


def _stop(files: ServerFiles | None) -> str:
    answer = ask(files, ("stop",)) if files is not None else None
    if answer is None or answer[0] != "stopping":
        return "ltvff: no server runs for this environment"
    pid = answer[1]
    if ended(pid, STOP_WAIT_S):
        return f"ltvff: stopped the server (pid {pid})"
    return f"ltvff: the server (pid {pid}) stops once the commands it runs have ended"


def ended(pid: int, wait_s: float) -> bool:
    """Whether process `pid` (not a child of this one) ends within `wait_s`."""
    try:
        handle = os.pidfd_open(pid)
    except ProcessLookupError:
        return True
    try:
        return bool(select.select([handle], [], [], wait_s)[0])
    finally:
        os.close(handle)


def _start(files: ServerFiles | None, idle_s: float, foreground: bool) -> None:
    from ltvff.server_start import serve_in_foreground, start_in_background

    assert files is not None
    found = found_server()
    if found is not None:
        usable = unusable(found[1]["snapshot"], STARTING_ENVIRONMENT) is None
        if usable and ask(files, ("status",)) is not None:
            print(f"ltvff: a server of this environment runs already (pid {found[1]['pid']})")
            return
        ask(files, ("stop",))  # another environment's, or stale: this one replaces it
    if foreground:
        serve_in_foreground(files, idle_s)
    else:
        print(start_in_background(files, idle_s))
