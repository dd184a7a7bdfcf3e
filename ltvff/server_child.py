"""A command's process, forked from the server: it becomes the client's process as a fresh one
would have been (its folder, environment, stdin, stdout and stderr, streams buffered as
Python makes them), runs `ltvff.cli.main` as the console does and leaves with its code."""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import io
import os
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Mapping, Sequence
from typing import NoReturn, TextIO

from ltvff.commands.common import EXIT_INTERRUPTED
from ltvff.server_snapshot import unbuffered

_PR_SET_PDEATHSIG = 1
_STREAM_NAMES = ("<stdin>", "<stdout>", "<stderr>")


Environment = tuple[Mapping[str, str], Mapping[str, str], Sequence[str]]
"""The client's environment, and what the server's imports set and removed in their own."""


def run_command(
    argv0: str,
    argv: Sequence[str],
    environment: Environment,
    ignored: Sequence[int],
    fds: Sequence[int],
    close_server: Callable[[], None],
) -> NoReturn:
    """In the forked child: close what is the server's (`close_server`), take the client's
    folder, `environment`, signals (`ignored` ignored, as a fresh Python process would have
    them), stdin, stdout and stderr (`fds`, then its folder), run the command, and leave;
    never return into the server."""
    try:
        server = os.getppid()
        close_server()
        os.setpgid(0, 0)  # its own group, signalled as a whole as a terminal would
        _end_with(server)
        _take_signals(ignored)
        _take_over(fds, environment)
        sys.argv = [argv0, *argv]
    except BaseException:
        with contextlib.suppress(BaseException):
            traceback.print_exc()
        os._exit(1)
    try:
        _leave(_exit_code(argv))
    finally:
        os._exit(1)


def _end_with(server: int) -> None:
    """Be sent SIGTERM if the server dies, so that no command writes on alone."""
    ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != server:  # it died before the request took effect
        os._exit(1)


def _take_signals(ignored: Sequence[int]) -> None:
    """Each signal ignored as the client's, else as Python sets it (Ctrl-C raises
    KeyboardInterrupt) or the system's default."""
    for number in signal.valid_signals() - {signal.SIGKILL, signal.SIGSTOP}:
        handler = signal.SIG_DFL
        if number in ignored:
            handler = signal.SIG_IGN
        elif number == signal.SIGINT:
            handler = signal.default_int_handler
        with contextlib.suppress(OSError, ValueError):  # those the C library keeps
            signal.signal(number, handler)


def _take_over(fds: Sequence[int], environment: Environment) -> None:
    stdin, stdout, stderr, folder = fds
    os.fchdir(folder)
    os.close(folder)
    client, changed, removed = environment
    os.environ.clear()
    os.environ.update(client)
    os.environ.update(changed)
    for key in removed:
        os.environ.pop(key, None)
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError, AttributeError):
            stream.flush()  # the server's, before its descriptors are replaced
    for target, fd in enumerate((stdin, stdout, stderr)):
        os.dup2(fd, target)
        os.close(fd)
    like = (sys.__stdin__, sys.__stdout__, sys.__stderr__)
    buffered = not unbuffered()
    sys.stdin, sys.stdout, sys.stderr = (
        _standard_stream(fd, like[fd], buffered) for fd in range(3)
    )
    sys.__stdin__, sys.__stdout__, sys.__stderr__ = sys.stdin, sys.stdout, sys.stderr
    importlib.invalidate_caches()  # folders listed by the server's imports are listed again
    random = sys.modules.get("numpy.random")
    if random is not None:
        random.seed()  # NumPy's global generator from fresh entropy, as a new process has it


def _standard_stream(fd: int, like: TextIO | None, buffered: bool) -> TextIO:
    """A stream on descriptor 0, 1 or 2 made as Python makes sys.stdin, stdout and stderr:
    line-buffered when on a terminal (stderr always), else `buffered` or written through (-u),
    with the encoding and errors of the server's own (the same environment chose them)."""
    write = fd != 0
    mode, buffering = ("wb", -1 if buffered else 0) if write else ("rb", -1)
    binary = open(fd, mode, buffering, closefd=False)  # noqa: SIM115 (the stream's own)
    raw = binary if isinstance(binary, io.FileIO) else binary.raw
    raw.name = _STREAM_NAMES[fd]
    stream = io.TextIOWrapper(
        binary,
        encoding=like.encoding if like else None,
        errors=like.errors if like else None,
        newline="\n",
        line_buffering=buffered and (fd == 2 or raw.isatty()),
        write_through=not buffered,
    )
    stream.mode = "w" if write else "r"  # type: ignore[misc]
    return stream


def _exit_code(argv: Sequence[str]) -> int:
    """main(argv)'s code, or the code Python gives what escapes it (argparse's SystemExit,
    an uncaught exception after its traceback)."""
    from ltvff.cli import main

    try:
        return main(argv)
    except SystemExit as exc:
        if exc.code is None or isinstance(exc.code, int):
            return exc.code or 0
        print(exc.code, file=sys.stderr)
        return 1
    except BaseException as exc:
        sys.excepthook(type(exc), exc, exc.__traceback__)
        return EXIT_INTERRUPTED if isinstance(exc, KeyboardInterrupt) else 1


def _leave(code: int) -> NoReturn:
    """Leave as the console does (ltvff.cli.exit_now), once the threads an ordinary exit waits
    for have ended: a forked process cannot end through sys.exit."""
    from ltvff.cli import exit_now

    current = threading.current_thread()
    for thread in threading.enumerate():
        if thread is not current and not thread.daemon:
            thread.join()
    exit_now(code)
