"""The server the console starts by itself (ltvff.server_autostart): after a command it ran at a
terminal, one starts, says so, and serves the next command; none starts without a terminal
(unless LTVFF_SERVER=1), with LTVFF_SERVER=0, while one starts (the lock) or while one of
another environment runs. Each case in a runtime folder of its own, every server stopped."""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.served import at_a_terminal
from ltvff.server_autostart import STARTING_LINE
from ltvff.server_files import ServerFiles, read_state

from .server_harness import TIMEOUT_S, Served, wait_until

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux only")

LISTING = ("blocks",)  # a command that is quick, and the same whether served or not


@pytest.fixture
def served(tmp_path: Path):
    served = Served(tmp_path)
    yield served
    state = read_state(served.files)
    served.pid = None if state is None else state["pid"]
    served.close()


def at_terminal(
    served: Served, *args: str, env: dict[str, str] | None = None
) -> tuple[int, bytes, bytes]:
    """A console command with standard error on a terminal, standard output a pipe: (exit
    code, stdout, what the terminal showed)."""
    return at_a_terminal(
        served.command(*args), cwd=served.work, env={**served.env, **(env or {})}, timeout=TIMEOUT_S
    )


def none_started(files: ServerFiles) -> bool:
    """No server runs and none starts: no state, and the lock free (a starting one holds it
    from before the console that started it exits)."""
    if read_state(files) is not None:
        return False
    if not Path(files.lock).exists():
        return True
    with open(files.lock) as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return False
    return True


def ready(served: Served) -> bool:
    return served.facts() is not None


def test_a_command_at_a_terminal_starts_the_server_for_the_next(served) -> None:
    code, first, shown = at_terminal(served, *LISTING)
    assert code == 0 and b"\nmodal_beam: " in first
    assert shown.endswith(f"{STARTING_LINE}\n".encode()), shown
    wait_until(lambda: ready(served), TIMEOUT_S, "the server started by the console")
    code, second, shown = at_terminal(served, *LISTING)
    assert (code, second, shown) == (0, first, b"")  # served, and nothing more said
    assert served.served() == 1


def test_none_starts_without_a_terminal_or_when_told_not_to(served) -> None:
    piped = served.ltvff(*LISTING)
    assert piped.returncode == 0 and STARTING_LINE.encode() not in piped.stderr
    assert none_started(served.files)
    code, _, shown = at_terminal(served, *LISTING, env={"LTVFF_SERVER": "0"})
    assert code == 0 and shown == b"" and none_started(served.files)
    told = served.ltvff(*LISTING, env={"LTVFF_SERVER": "1"})  # a script that wants one
    assert told.stderr.endswith(f"{STARTING_LINE}\n".encode())
    wait_until(lambda: ready(served), TIMEOUT_S, "the server started with LTVFF_SERVER=1")


def test_none_starts_while_one_starts_or_another_environments_runs(served) -> None:
    Path(served.files.folder).mkdir(mode=0o700)  # as the console makes it
    lock = os.open(served.files.lock, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(lock, fcntl.LOCK_EX)  # as a server that starts holds it
        code, _, shown = at_terminal(served, *LISTING)
        assert code == 0 and shown == b""
    finally:
        os.close(lock)
    assert none_started(served.files)
    served.start()  # in this environment; a command of another one runs alone, starts none
    code, _, shown = at_terminal(served, *LISTING, env={"LTVFF_EXAMPLE": "other"})
    assert code == 0 and shown == b""
    assert served.served() == 0 and read_state(served.files)["pid"] == served.pid


@pytest.mark.parametrize(
    ("command", "kept"),
    [
        (["-X", "utf8", "SCRIPT", "run"], ["-X", "utf8", "SCRIPT"]),
        (["-c", "CODE", "run", "--force"], ["-c", "CODE"]),
        (["-m", "probe_module", "run"], ["-m", "probe_module"]),
    ],
)
def test_the_server_starts_as_the_command_was_started(command, kept, tmp_path) -> None:
    """`ltvff serve` by the command's interpreter, with its options and its script, module or
    code (what makes sys.path: a server serves only commands whose sys.path is its own)."""
    probe = "from ltvff.server_autostart import serve_command; print(serve_command())"
    for name in ("console.py", "probe_module.py"):
        (tmp_path / name).write_text(probe)
    named = {"SCRIPT": str(tmp_path / "console.py"), "CODE": probe}
    command, kept = ([named.get(a, a) for a in args] for args in (command, kept))
    done = subprocess.run(
        [sys.executable, *command], cwd=tmp_path, capture_output=True, text=True, check=True
    )
    assert done.stdout == f"{[sys.executable, *kept, 'serve']}\n"


def test_a_server_that_could_not_start_is_not_tried_again_at_every_command(tmp_path) -> None:
    runtime = tmp_path / ("r" * 120)  # too long a path for the socket: `ltvff serve` fails
    runtime.mkdir(mode=0o700)
    served = Served(tmp_path, env={"XDG_RUNTIME_DIR": str(runtime)})
    files = ServerFiles(str(runtime / "ltvff"))
    try:
        code, _, shown = at_terminal(served, *LISTING)
        assert code == 0 and STARTING_LINE.encode() in shown
        wait_until(lambda: none_started(files), TIMEOUT_S, "the failed start to end")
        why = Path(files.autostart).read_text()
        assert "could not start" in why and "too long" in why, why
        assert at_terminal(served, *LISTING)[2] == b""  # not tried again
        os.utime(files.autostart, (0, 0))  # long ago: tried again
        assert STARTING_LINE.encode() in at_terminal(served, *LISTING)[2]
        wait_until(lambda: none_started(files), TIMEOUT_S, "the second start to end")
    finally:
        served.close()
