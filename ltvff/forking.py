"""Processes forked from the job's process to work beside it (ltvff.drawing,
ltvff.forked_logger): on Linux only, where a fork starts at once with the job's modules, and
only from a process a fork can copy safely (fork_safe: the rule of blocks.forks). A process
that may not fork (a test process or a user's program that has started threads, rerun's among
them) does the work in itself; Python 3.12's warning about forking a multi-threaded process is
not for the BLAS pools that rule allows.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import warnings
from collections.abc import Callable
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import Any, Self, TypeVar

from blocks.forks import forks_allowed, no_foreign_threads

T = TypeVar("T")

FORKS = forks_allowed()
"""Forked workers allowed: on Linux, unless LTVFF_FORK_WORKERS=0 (blocks.forks)."""


def fork_safe() -> bool:
    """Whether this process may fork a worker now: FORKS, and no thread but this one and the
    BLAS pools (blocks.forks.no_foreign_threads)."""
    return FORKS and no_foreign_threads()


def _quietly(fork: Callable[[], Any]) -> Any:
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "This process .* is multi-threaded", DeprecationWarning)
        return fork()


def start(target: Callable[..., None], *args: Any, daemon: bool) -> tuple[BaseProcess, Connection]:
    """A forked process running target(its end of a pipe, ours, *args), and our end (the
    process should close ours, so that it sees EOF when this process is gone)."""
    context = multiprocessing.get_context("fork")
    ours, theirs = context.Pipe()
    process = context.Process(target=target, args=(theirs, ours, *args), daemon=daemon)
    _quietly(process.start)
    theirs.close()
    return process, ours


def fork() -> int:
    """os.fork(): 0 in the child, the child's pid in the parent."""
    pid: int = _quietly(os.fork)
    return pid


def call_forked(function: Callable[..., T], *args: Any, set_up: Callable[[], None]) -> T:
    """function(*args) in a process forked for it when fork_safe (`set_up()` first there: the
    process ends with the call), else here: its result, or the exception it raised. The
    forked process ignores Ctrl-C, and this one waits for it: what it was asked to do is done
    whole or not at all."""
    if not fork_safe():
        return function(*args)
    reader, writer = multiprocessing.Pipe(duplex=False)
    pid = fork()
    if pid == 0:
        try:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            reader.close()
            try:
                set_up()
                answer = True, function(*args)
            except BaseException as exc:
                answer = False, exc
            try:
                writer.send(answer)
            except Exception as exc:  # an answer that does not pickle: what it was, said
                writer.send((False, RuntimeError(f"{answer[1]!r}, not sent back: {exc}")))
        finally:
            os._exit(0)
    writer.close()
    try:
        ok, value = reader.recv()
    except EOFError:
        ok, value = False, RuntimeError("a forked process ended before it answered")
    finally:
        reader.close()
        os.waitpid(pid, 0)
    if not ok:
        raise value
    return value


class ClosedOnExit:
    """A context manager whose exit calls `self.close()` (the workers' owners)."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
