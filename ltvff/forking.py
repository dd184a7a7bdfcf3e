"""Processes forked from the job's process to work beside it (ltvff.drawing,
ltvff.forked_logger): on Linux only, where a fork starts at once with the job's modules.

The job's process has no threads of its own when it forks, only numpy's BLAS workers, which a
child rebuilds; Python 3.12's warning about forking a multi-threaded process is not for them.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import warnings
from collections.abc import Callable
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import Any, Self

# Opt-in (LTVFF_FORK_WORKERS=1, Linux only): a full suite run once hung with a forked recording
# process blocked on a lock (a fork of a process with threads); until that is understood the
# figures and the recording are made in the job's process by default.
FORKS = sys.platform.startswith("linux") and os.environ.get("LTVFF_FORK_WORKERS") == "1"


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


class ClosedOnExit:
    """A context manager whose exit calls `self.close()` (the workers' owners)."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
