"""The console script leaves without the interpreter's teardown (ltvff.cli.leave), and loses
nothing by it: the exit code, buffered output and the exit handlers (multiprocessing's, rerun's,
logging's) all run as in an ordinary exit; a thread still running is waited for."""

from __future__ import annotations

import subprocess
import sys


def _run(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)


def test_leave_keeps_the_code_the_output_and_the_exit_handlers() -> None:
    done = _run(
        "import atexit, sys\n"
        "from ltvff.cli import leave\n"
        "atexit.register(lambda: print('handler ran'))\n"
        "print('buffered', end=' ')\n"
        "sys.stderr.write('to stderr')\n"
        "leave(3)\n"
        "print('never')\n"
    )
    assert done.returncode == 3
    assert done.stdout == "buffered handler ran\n"
    assert done.stderr == "to stderr"


def test_leave_waits_for_a_running_thread() -> None:
    done = _run(
        "import threading, time\n"
        "from ltvff.cli import leave\n"
        "def late(): time.sleep(0.3); print('thread finished', flush=True)\n"
        "threading.Thread(target=late).start()\n"
        "leave(0)\n"
    )
    assert done.returncode == 0
    assert done.stdout == "thread finished\n"


def test_the_console_script_gives_mains_exit_code() -> None:
    done = _run("from ltvff.cli import console; console()\n")
    assert done.returncode == 2  # no command given: argparse's usage error
    assert "usage: ltvff" in done.stderr
    bad = subprocess.run(
        [sys.executable, "-m", "ltvff.cli", "check", "--set", "blocks.ff.zeta_s=abc"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2
    assert bad.stderr == (
        "ltvff: error: blocks.ff.zeta_s: must be a number or array of numbers, got 'abc'\n"
    )


def test_a_command_whose_output_is_no_longer_read_stops_quietly() -> None:
    """`ltvff blocks | head -0`: standard output's reader is gone before the command prints; it
    exits as SIGPIPE would end it (141), with nothing on stderr."""
    command = [sys.executable, "-c", "from ltvff.cli import console; console()", "blocks"]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert process.stdout is not None and process.stderr is not None
    process.stdout.close()  # long before the imports are done and the list printed
    assert process.wait(timeout=60) == 141
    assert process.stderr.read() == b""


def test_a_broken_pipe_that_is_not_standard_outputs_is_an_error(monkeypatch, capsys) -> None:
    from ltvff import cli
    from ltvff.commands import blocks

    def broken(args: object) -> int:
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(blocks, "run", broken)
    assert cli.main(["blocks"]) == cli.EXIT_BAD_INPUT
    assert capsys.readouterr().err == "ltvff: error: Broken pipe\n"
