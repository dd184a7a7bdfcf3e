"""Figures drawn in a worker process, in parallel with the job that asks for them.

A job knows most of its figures only once it has run, but drawing them (matplotlib's import,
text layout, PNG encoding) costs more than the run: so a `Drawer` starts its worker when the job
starts, the worker imports and warms up matplotlib while the job checks, builds and runs (and
makes the empty figures of ltvff.figure_panels.AHEAD, ticks included, until it is asked), and then
draws the job's `FigureTask`s (a drawing function of ltvff.figures by name, its arrays and
text, its file), each submit's after the last (a figure that needs no run, such as a plant's
Bode plot, is submitted before the build), in up to `processes` processes forked from it,
warm. Each figure comes back as PNG, and the job writes the files (each atomically) once it
has them all: a job that fails first leaves none of them, and none is touched before. The
job's own process never imports matplotlib. The worker is forked on Linux (it starts at once
with the parent's modules); elsewhere, and with `processes=0`, the figures are drawn in the
job's process.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Any

from blocks.files import write_bytes_atomic
from ltvff import forking

PROCESSES = 2  # copies drawing one list of figures side by side, at most; no more than the cores

Answer = tuple[bool, Any]  # (True, the PNG) or (False, the exception raised)


@dataclass(frozen=True)
class FigureTask:
    """One figure to draw: the name of its drawing function in the DRAWINGS of `module`
    (ltvff.figures, or another module of figures, imported where it is drawn), the arguments
    (arrays, numbers and text: a task crosses to a worker process) and the PNG file."""

    drawing: str
    args: tuple[Any, ...]
    path: Path
    module: str = "ltvff.figures"


_COPIES: set[int] = set()  # in a worker: the processes it forked that are drawing


def _draw(task: FigureTask) -> Answer:
    """The task's figure as PNG, or the error drawing it."""
    from ltvff import figures

    try:
        return True, figures.png(task)
    except Exception as exc:
        return False, exc


def _shares(drawings: Sequence[FigureTask], processes: int) -> list[list[int]]:
    """The drawings (indices) each process draws: the costliest first, each to the process
    with the least to draw so far (ltvff.figures.COSTS; 1 for a drawing it does not list)."""
    from ltvff.figures import COSTS

    cost = [COSTS.get(task.drawing, 1.0) for task in drawings]
    shares: list[list[int]] = [[] for _ in range(processes)]
    loads = [0.0] * processes
    for i in sorted(range(len(drawings)), key=lambda i: -cost[i]):
        least = loads.index(min(loads))
        shares[least].append(i)
        loads[least] += cost[i]
    return shares


@dataclass
class _Batch:
    """One list of drawings, drawn by copies of the worker forked for it (each copy's pipe,
    pid and share), and the answers they have sent so far."""

    size: int
    copies: dict[Connection, tuple[int, list[int]]] = field(default_factory=dict)
    answers: dict[int, Answer] = field(default_factory=dict)

    def collect(self, reader: Connection) -> None:
        """The answers of the copy at `reader` (it has sent them, or ended)."""
        pid, share = self.copies.pop(reader)
        try:
            self.answers.update(zip(share, reader.recv(), strict=True))
        except EOFError:
            died = RuntimeError("a figure-drawing process ended unexpectedly")
            self.answers.update(dict.fromkeys(share, (False, died)))
        reader.close()
        os.waitpid(pid, 0)
        _COPIES.discard(pid)

    def answered(self) -> list[Answer]:
        return [self.answers[i] for i in range(self.size)]


def _start_drawing(drawings: Sequence[FigureTask], processes: int) -> _Batch:
    """The drawings shared between `processes` copies of this warm process, forked now: this
    one stays free to take the next drawings, which start at once beside them."""
    batch = _Batch(len(drawings))
    for share in _shares(drawings, processes):
        if not share:
            continue
        reader, writer = multiprocessing.Pipe(duplex=False)
        pid = forking.fork()
        if pid == 0:  # the copy: draw its share, answer, and leave without any clean-up
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            try:
                writer.send([_draw(drawings[i]) for i in share])
            finally:
                os._exit(0)
        _COPIES.add(pid)
        writer.close()
        batch.copies[reader] = (pid, share)
    return batch


def _stop(*_: object) -> None:
    """The worker told to stop: its copies first, so that none writes a file after it."""
    for pid in _COPIES:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    os._exit(1)


def _make_ahead_until_asked(connection: Connection) -> None:
    """Make the figures of ltvff.figure_panels.AHEAD that none is made of yet, one by one,
    until drawings arrive."""
    from ltvff import figure_panels

    for panels in figure_panels.AHEAD:
        if connection.poll():
            return
        if not figure_panels.made_ahead(panels):
            figure_panels.make_ahead(panels)


def _serve(connection: Connection, parent_end: Connection, processes: int) -> None:
    """The worker: warm up matplotlib and make figures ahead, then draw each list of drawings
    received (in copies of itself, a list beside those before it) and answer them in turn,
    until EOF; figures are made ahead while nothing is drawing."""
    parent_end.close()  # so that a parent that dies ends this worker (EOF), not strands it
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    signal.signal(signal.SIGTERM, _stop)
    from ltvff import figures

    figures.warm_up()
    drawing: deque[_Batch] = deque()  # in the order received, answered in that order
    while True:
        if not drawing:
            _make_ahead_until_asked(connection)  # for the drawings that come next
        copies = [reader for batch in drawing for reader in batch.copies]
        for ready in wait([connection, *copies]):
            if ready is connection:
                try:
                    drawing.append(_start_drawing(connection.recv(), processes))
                except EOFError:
                    return
            else:
                next(batch for batch in drawing if ready in batch.copies).collect(ready)
        while drawing and not drawing[0].copies:
            connection.send(drawing.popleft().answered())


class Drawer(forking.ClosedOnExit):
    """Draws figure tasks in `processes` processes side by side (default PROCESSES, at most one
    per core; 0: in this process), of a worker started now. A context manager: leaving it
    stops the worker."""

    def __init__(self, processes: int | None = None) -> None:
        wanted = PROCESSES if processes is None else processes
        count = min(wanted, os.cpu_count() or 1) if forking.fork_safe() else 0
        self._worker: BaseProcess | None = None
        self._batches: list[tuple[list[FigureTask], bool]] = []  # each submit's, and if sent
        if count > 0:
            self._worker, self._connection = forking.start(_serve, count, daemon=True)

    def submit(self, tasks: Sequence[FigureTask]) -> None:
        """Start drawing the tasks (in this process: when drawn() is called), after those
        submitted before: a figure that needs no run can be drawn while the job runs."""
        drawings = list(tasks)
        sent = False
        if self._worker is not None and drawings:
            try:
                self._connection.send(drawings)
                sent = True
            except OSError:  # the worker is gone (killed, or failed to start): draw here
                self._worker = None
        self._batches.append((drawings, sent))

    def drawn(self) -> list[Path]:
        """The files of every task submitted, in the order submitted, written once all are
        drawn; else the first error of a drawing, raised once the others are drawn."""
        answers = [answer for batch in self._batches for answer in self._answers(*batch)]
        for ok, error in answers:
            if not ok:
                raise error
        tasks = [task for batch, _ in self._batches for task in batch]
        self._batches = []
        pngs = (png for _, png in answers)
        return [write_bytes_atomic(task.path, png) for task, png in zip(tasks, pngs, strict=True)]

    def _answers(self, drawings: list[FigureTask], sent: bool) -> list[Answer]:
        """The answers of one submit's drawings: the worker's, when they were sent to it and it
        lives to answer, else drawn here."""
        if sent and self._worker is not None:
            try:
                return self._connection.recv()
            except (EOFError, OSError):  # the worker died while drawing: draw them here
                self._worker = None
        return [_draw(task) for task in drawings]

    def draw(self, tasks: Sequence[FigureTask]) -> list[Path]:
        """submit() the tasks and wait until they are drawn()."""
        self.submit(tasks)
        return self.drawn()

    def close(self) -> None:
        """Stop the worker (idle once drawn() has returned: no figure is cut short); the
        figures submitted and not drawn() are not written."""
        worker, self._worker = self._worker, None
        self._batches = []
        if worker is not None:
            self._connection.close()
            worker.terminate()
            worker.join()
