"""A warm server (`ltvff serve`) for the benchmarks' served rows: started in a runtime folder of
its own, used by the console script in the environment it started in."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

CONSOLE = (str(Path(sys.executable).parent / "ltvff"),)  # the console script: uses a server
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


@contextmanager
def warm_server(prefix: str) -> Iterator[Path]:
    """A temporary folder (named from `prefix`) with a server running, its runtime folder in
    there, until the block ends."""
    with tempfile.TemporaryDirectory(prefix=prefix) as folder:
        runtime = Path(folder) / "runtime"
        runtime.mkdir(mode=0o700)
        _RUNTIME["XDG_RUNTIME_DIR"] = str(runtime)
        assert "serving at" in serve("--idle-timeout", "900")
        try:
            yield Path(folder)
        finally:
            serve("--stop")
            _RUNTIME.clear()
