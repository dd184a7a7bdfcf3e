"""The `ltvff` console script: a command is run by the warm server of this Python environment
(`ltvff serve`, docs/server.md) when one runs and would behave exactly as this process, else
here as ltvff.cli.console runs it, which at a terminal then starts the server for the next
commands (ltvff.server_autostart). Only the standard library is imported before that is known,
and only what finding a server takes until one is found.
"""

from __future__ import annotations

import os
import sys
import warnings  # (loaded with the interpreter)

TYPE_CHECKING = False
if TYPE_CHECKING:
    from collections.abc import Sequence
    from typing import NoReturn

SERVER_ENV = "LTVFF_SERVER"
"""0: the console never uses a server, nor starts one; 1: it starts one after a command it ran
itself, also without a terminal; unset: at a terminal (ltvff.server_autostart)."""

STARTING_ENVIRONMENT = dict(os.environ)
"""The environment as this process started, before an import changed it (threadpoolctl sets
KMP_DUPLICATE_LIB_OK): what a server started from this process compares with its clients'."""

BLAS_SPIN = ("OPENBLAS_THREAD_TIMEOUT", "18")
"""How long OpenBLAS's idle threads spin before they sleep: 2^18 cycles (~0.1 ms), not its
default 2^28 (~0.1 s), which each new thread spends at start (two pools, NumPy's and SciPy's:
0.25 s of CPU at every import) and after every threaded call, taking the cores from the
command's own work and its drawing and sweep processes. Read by OpenBLAS when it loads: set
before the first import of NumPy, unless the environment sets it."""

STARTING_WARNINGS = (list(warnings.filters), warnings.formatwarning)
"""The warning filters and format as this process started, before ltvff.cli.main set its own:
what a server started from this process gives the commands it runs."""


def console() -> NoReturn:
    """Run the command of sys.argv through the server, or here: exit with its code."""
    argv = sys.argv[1:]
    code = served(argv)
    if code is None:
        os.environ.setdefault(*BLAS_SPIN)  # a server's commands: set by its own, as here
        from ltvff.cli import leave, main

        code = main(argv)
        _start_server_for_next_commands(argv)
        leave(code)
    sys.stderr.flush()  # what this process printed itself (a server that stopped mid-command)
    os._exit(code)


def _start_server_for_next_commands(argv: Sequence[str]) -> None:
    """After a command run here, at a terminal: start this environment's server, and say so,
    when none runs (ltvff.server_autostart)."""
    from ltvff import server_autostart

    if server_autostart.wanted(
        argv, STARTING_ENVIRONMENT
    ) and server_autostart.start_for_next_commands(STARTING_ENVIRONMENT):
        print(server_autostart.STARTING_LINE, file=sys.stderr)


def served(argv: Sequence[str]) -> int | None:
    """The exit code of `argv` run by this environment's server, or None when no server may
    run it (none, LTVFF_SERVER=0, `ltvff serve` itself, not Linux, stale, refused). A server
    found stale is told to check its files again: it stops."""
    if os.environ.get(SERVER_ENV) == "0" or list(argv[:1]) == ["serve"]:
        return None
    if not sys.platform.startswith("linux"):
        return None
    from ltvff.server_files import found_server

    found = found_server()
    if found is None:
        return None
    from ltvff.server_snapshot import unusable

    files, state = found
    verdict = unusable(state["snapshot"], STARTING_ENVIRONMENT)
    if verdict is not None and not verdict[1]:  # another environment's: left alone
        return None
    from ltvff import server_client

    if verdict is None:
        return server_client.run_by_server(files, state["token"], argv)
    server_client.tell(files, ("recheck",))
    return None


if __name__ == "__main__":
    console()
