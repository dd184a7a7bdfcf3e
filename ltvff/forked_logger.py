"""A logger run in a process of its own, forked and warmed up before the run it logs.

A recording costs more than the run it records (rerun's import and first use, encoding and
writing): a `LoggerProcess` forks when the job starts and warms up there (`warm_up()`, e.g.
the recording's libraries imported: never in the job's process); `logger(make)` is the Logger
to hand the run, which sends the process the factory `make` (pickled: a module-level function,
or a functools.partial of one with plain data), a SystemView of the run's System and every
chunk as the run sends them; the process makes the real logger and hands it all that. The
run's `finish` returns at once; `wait()` is where the job learns that the logger finished (or
raises its error). On platforms without fork the logger is made and run in this process.
"""

from __future__ import annotations

import contextlib
import queue
import signal
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import TYPE_CHECKING, Any

import numpy as np

from blocks import Logger
from ltvff import forking

if TYPE_CHECKING:
    from blocks import System


@dataclass(frozen=True)
class DeclaredBlock:
    """A block as a logger reads it: the (name, unit) components it declares per output."""

    components: Mapping[str, tuple[tuple[str, str], ...]]


@dataclass(frozen=True)
class SystemView:
    """What a logger reads of the System it logs (RerunRecording, blocks.loggers), picklable:
    its name, Ts, logged signals and their slices, and each block's declared components."""

    name: str
    Ts: float
    logged: tuple[str, ...]
    signals: Mapping[str, slice]
    blocks: Mapping[str, DeclaredBlock]

    @classmethod
    def of(cls, system: System) -> SystemView:
        blocks = {path: DeclaredBlock(dict(b.components)) for path, b in system.blocks.items()}
        return cls(system.name, system.Ts, system.logged, dict(system.signals), blocks)


def _received(connection: Connection) -> queue.SimpleQueue[Any]:
    """The messages of the connection, read as they come by a thread: the run never waits for
    this process to take a chunk."""
    messages: queue.SimpleQueue[Any] = queue.SimpleQueue()

    def read() -> None:
        try:
            while (message := connection.recv()) is not None:
                messages.put(message)
        except EOFError:  # the job ended without a run: nothing to log
            pass
        messages.put(None)

    threading.Thread(target=read, daemon=True).start()
    return messages


def _run_logger(messages: queue.SimpleQueue[Any]) -> BaseException | None:
    """Make the logger, start it, hand it each chunk until the finish; its first error."""
    first = messages.get()
    if first is None:
        return None
    make, system, samples = first
    try:
        logger: Logger = make()
        logger.start(system, samples)
    except Exception as exc:
        while messages.get() is not None:
            pass
        return exc
    error: BaseException | None = None
    while (chunk := messages.get()) is not None:
        if error is None:
            try:
                logger.chunk(*chunk)
            except Exception as exc:
                error = exc
    try:
        logger.finish()
    except Exception as exc:
        error = error or exc
    return error


def _serve(connection: Connection, parent_end: Connection, warm_up: Callable[[], None]) -> None:
    """The process: warm up, run the logger the job sends, answer with its error (or None)."""
    parent_end.close()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the job's: it finishes the run
    messages = _received(connection)
    warm_up()
    error = _run_logger(messages)
    with contextlib.suppress(BrokenPipeError):
        connection.send(error)


class LoggerProcess(forking.ClosedOnExit):
    """A process forked now that warms up (`warm_up()`) and then runs the logger of the job's
    run (see the module); with `warm_up` None, no process: the logger runs here. A context
    manager: leaving it stops the process (close)."""

    def __init__(self, warm_up: Callable[[], None] | None) -> None:
        self._worker: BaseProcess | None = None
        self._connection: Connection | None = None
        self._used = False
        if warm_up is not None and forking.fork_safe():
            # not a daemon: a job that ends early still waits for its recording to be written
            self._worker, self._connection = forking.start(_serve, warm_up, daemon=False)

    def logger(self, make: Callable[[], Logger]) -> Logger:
        """The Logger of the run: the one `make()` makes, in the process (here, without one)."""
        if self._worker is None:
            return make()
        self._used = True
        return _Forwarding(self, make)

    def send(self, message: object) -> None:
        """Hand the process a message; a process that has died is reported by wait()."""
        assert self._connection is not None
        with contextlib.suppress(BrokenPipeError, ConnectionResetError):
            self._connection.send(message)

    def wait(self) -> None:
        """Wait for the logger to finish; raise its error, if it had one."""
        worker, connection, self._worker = self._worker, self._connection, None
        if worker is None or connection is None:
            return
        try:
            error = connection.recv()
        except EOFError:
            error = RuntimeError("the process of a logger ended unexpectedly")
        finally:
            connection.close()
            worker.join()
        if error is not None:
            raise error

    def close(self) -> None:
        """Stop the process: at once when it was given no logger, else once its logger is done
        (the job's end waits for it)."""
        worker, connection, self._worker = self._worker, self._connection, None
        if worker is not None and connection is not None:
            connection.close()
            if not self._used:
                worker.terminate()
                worker.join()


class _Forwarding:
    """The run's side of a LoggerProcess: what it hands a logger, sent to the process."""

    def __init__(self, process: LoggerProcess, make: Callable[[], Logger]) -> None:
        self._process, self._make = process, make

    def start(self, system: System, samples: int) -> None:
        self._process.send((self._make, SystemView.of(system), samples))

    def chunk(self, t: np.ndarray, signals: dict[str, np.ndarray]) -> None:
        self._process.send((t, signals))

    def finish(self) -> None:
        self._process.send(None)
