"""A warm server for the benchmarks' served rows, started as a user's is: by the console after a
command at a terminal (ltvff.server_autostart), in a runtime folder of its own, and used by the
console script in the environment it started in."""

from __future__ import annotations

import contextlib
import os
import pty
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ltvff.server_autostart import STARTING_LINE

CONSOLE = (str(Path(sys.executable).parent / "ltvff"),)  # the console script: uses a server
READY_S = 300.0
_RUNTIME: dict[str, str] = {}  # the server's runtime folder, while one runs


def served_environment() -> dict[str, str]:
    """The environment of the server and of the commands it serves: this one without pytest's
    PYTEST_CURRENT_TEST (it names the current test: a server is used only by commands of the
    environment it started in), with the server's runtime folder."""
    kept = {k: v for k, v in os.environ.items() if k != "PYTEST_CURRENT_TEST"}
    return kept | _RUNTIME


def serve(*args: str) -> str:
    """What `ltvff serve ARGS` printed."""
    done = subprocess.run(
        [*CONSOLE, "serve", *args], capture_output=True, text=True, env=served_environment()
    )
    return done.stdout + done.stderr


def served_count() -> int:
    """How many commands the running server has served (it must be the one used here)."""
    status = serve("--status")
    assert "commands served" in status and "not used here" not in status, status
    return int(status.split(" commands served")[0].rsplit(" ", 1)[-1])


def at_a_terminal(command: list[str], **options: Any) -> tuple[int, bytes, bytes]:
    """Run `command` (subprocess.run's `options`) with standard error on a terminal (a
    pseudo-terminal's) and standard output a pipe: (exit code, stdout, what the terminal
    showed, its line ends as written)."""
    leader, follower = pty.openpty()
    try:
        done = subprocess.run(
            command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=follower, **options
        )
    finally:
        os.close(follower)
    shown = b""
    with contextlib.suppress(OSError):  # EIO once all is read
        while chunk := os.read(leader, 65536):
            shown += chunk
    os.close(leader)
    return done.returncode, done.stdout, shown.replace(b"\r\n", b"\n")


def start_at_a_terminal() -> None:
    """A command at a terminal, after which the console starts the server; back once the
    server answers."""
    environment = served_environment()
    environment.pop("LTVFF_SERVER", None)  # the default: a server at a terminal
    code, _, shown = at_a_terminal([*CONSOLE, "blocks"], env=environment)
    assert code == 0 and STARTING_LINE in shown.decode(), shown
    deadline = time.monotonic() + READY_S
    while "commands served" not in serve("--status"):
        assert time.monotonic() < deadline, "the server did not start"
        time.sleep(0.05)


@contextmanager
def warm_server(prefix: str) -> Iterator[Path]:
    """A temporary folder (named from `prefix`) with a server running, its runtime folder in
    there, until the block ends."""
    with tempfile.TemporaryDirectory(prefix=prefix) as folder:
        runtime = Path(folder) / "runtime"
        runtime.mkdir(mode=0o700)
        _RUNTIME["XDG_RUNTIME_DIR"] = str(runtime)
        start_at_a_terminal()
        try:
            yield Path(folder)
        finally:
            serve("--stop")
            _RUNTIME.clear()
