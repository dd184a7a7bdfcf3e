"""Figures drawn in a worker process, in parallel with the job that asks for them.

A job knows its figures only once it has run, but drawing them (matplotlib's import, text
layout, PNG encoding) costs more than the run: so a `Drawer` starts its worker when the job
starts, the worker imports and warms up matplotlib while the job checks, builds and runs (and
makes the empty figures of ltvff.figure_panels.AHEAD, ticks included, until it is asked), and then
draws the job's `FigureTask`s (a drawing function of ltvff.figures by name, its arrays and
text, its file) in up to `processes` processes forked from it, warm, or copies those drawn
before with the same arguments and settings (ltvff.figure_cache). Each figure is drawn
into a temporary file beside its own, which the job moves into place once it has them all: a
job that fails first leaves none of them. The job's own process never imports matplotlib.
The worker is forked on Linux (it starts at once with the parent's modules); elsewhere, and
with `processes=0`, the figures are drawn in the job's process.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
from collections.abc import Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Any

from blocks.files import publish, temporary_beside
from ltvff import forking

PROCESSES = 2  # drawing side by side, at most; no more than the cores

Answer = tuple[bool, Any]  # (True, None) or (False, the exception raised)


@dataclass(frozen=True)
class FigureTask:
    """One figure to draw: the name of its drawing function in the DRAWINGS of `module`
    (ltvff.figures, or another module of figures, imported where it is drawn), the arguments
    (arrays, numbers and text: a task crosses to a worker process) and the PNG file."""

    drawing: str
    args: tuple[Any, ...]
    path: Path
    module: str = "ltvff.figures"


FIGURES = "ltvff.figures"
Drawing = tuple[FigureTask, Path, str | None]
"""A task, the temporary file it is drawn into, and its figure's key (ltvff.figure_cache) when
the job knows it."""
_COPIES: set[int] = set()  # in a worker: the processes it forked that are drawing


def _draw(task: FigureTask, tmp: Path, figure_key: str | None = None) -> Answer:
    """Draw the task's figure into `tmp`, or copy the one drawn before (ltvff.figure_cache),
    and keep what is drawn; an error writing it names the figure's file."""
    from ltvff import figure_cache, figures

    try:
        if figure_key is None:
            environment = figure_cache.drawing_environment(task.module)
            figure_key = figure_cache.key(environment, figure_cache.payload(task))
        if not figure_cache.copy_kept(figure_key, tmp):
            figures.draw(task, tmp)
            figure_cache.keep(figure_key, tmp)
    except OSError as exc:
        return False, _naming(exc, task.path)
    except Exception as exc:
        return False, exc
    return True, None


def _naming(exc: OSError, path: Path) -> OSError:
    """The same error about the figure's file, not its temporary."""
    return OSError(exc.errno, exc.strerror or str(exc), str(path))


def _shares(drawings: Sequence[Drawing], processes: int) -> list[list[int]]:
    """The drawings (indices) each process draws: the costliest first, each to the process
    with the least to draw so far (ltvff.figures.COSTS; 1 for a drawing it does not list)."""
    from ltvff.figures import COSTS

    cost = [COSTS.get(task.drawing, 1.0) for task, _, _ in drawings]
    shares: list[list[int]] = [[] for _ in range(processes)]
    loads = [0.0] * processes
    for i in sorted(range(len(drawings)), key=lambda i: -cost[i]):
        least = loads.index(min(loads))
        shares[least].append(i)
        loads[least] += cost[i]
    return shares


def _draw_side_by_side(drawings: Sequence[Drawing], processes: int) -> list[Answer]:
    """Every drawing's answer, the drawings shared between this process and processes - 1
    forked from it (each a copy of this warm process)."""
    shares = _shares(drawings, processes)
    forked = []
    for share in shares[1:]:
        if not share:
            continue
        reader, writer = multiprocessing.Pipe(duplex=False)
        pid = forking.fork()
        if pid == 0:  # the copy: draw its share, answer, and leave without any clean-up
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            try:
                writer.send([_draw(*drawings[i]) for i in share])
            finally:
                os._exit(0)
        _COPIES.add(pid)
        writer.close()
        forked.append((pid, reader, share))
    answers = {i: _draw(*drawings[i]) for i in shares[0]}
    for pid, reader, share in forked:
        try:
            answers.update(zip(share, reader.recv(), strict=True))
        except EOFError:
            died = RuntimeError("a figure-drawing process ended unexpectedly")
            answers.update(dict.fromkeys(share, (False, died)))
        os.waitpid(pid, 0)
        _COPIES.discard(pid)
    return [answers[i] for i in range(len(drawings))]


def _stop(*_: object) -> None:
    """The worker told to stop: its copies first, so that none writes a file after it."""
    for pid in _COPIES:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    os._exit(1)


def _prepare_until_asked(connection: Connection, ahead: bool) -> None:
    """Until drawings arrive (looked for between steps of about 10 ms): when `ahead`, make the
    figures of figure_panels.AHEAD that are not made yet (error.png's first: a run of a new
    design draws it at once), then warm matplotlib up (a warm-up's step is longer, and the
    figures that need it are those a new design copies from the figure cache)."""
    from ltvff import figure_panels, figures

    for panels in figure_panels.missing_ahead() if ahead else []:
        if connection.poll():
            return
        figure_panels.make_ahead(panels, connection.poll)
    figures.warm_up(connection.poll)


def _serve(connection: Connection, parent_end: Connection, processes: int, ahead: bool) -> None:
    """The worker: tell the job its drawing environment (ltvff.figure_cache), warm up
    matplotlib and make figures ahead (when `ahead`) until asked, then answer each list of
    drawings received until EOF."""
    parent_end.close()  # so that a parent that dies ends this worker (EOF), not strands it
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    signal.signal(signal.SIGTERM, _stop)
    from ltvff import figure_cache

    connection.send(figure_cache.drawing_environment(FIGURES))
    _prepare_until_asked(connection, ahead)
    while True:
        try:
            drawings = connection.recv()
        except EOFError:
            return
        connection.send(_draw_side_by_side(drawings, processes))


class Drawer(forking.ClosedOnExit):
    """Draws figure tasks in `processes` processes side by side (default PROCESSES, at most one
    per core; 0: in this process), of a worker started now, which makes the figures of
    figure_panels.AHEAD while it waits when `ahead` (a run's and a comparison's; a job whose
    figures are none of them, such as a sweep's, would only take a core from its runs). A
    context manager: leaving it stops the worker."""

    def __init__(self, processes: int | None = None, ahead: bool = True) -> None:
        from ltvff import figure_cache

        figure_cache.folder()  # refused or warned of before the job runs, and before the fork
        wanted = PROCESSES if processes is None else processes
        count = min(wanted, os.cpu_count() or 1) if forking.fork_safe() else 0
        self._worker: BaseProcess | None = None
        self._drawings: list[Drawing] = []
        self._copied: set[int] = set()  # of the drawings: those copied from the figure cache
        self._environment: bytes | None = None  # the worker's drawing environment, once told
        if count > 0:
            self._worker, self._connection = forking.start(_serve, count, ahead, daemon=True)

    def submit(self, tasks: Sequence[FigureTask]) -> None:
        """Start drawing the tasks (in this process: when drawn() is called), those of
        ltvff.figures drawn before copied here at once; one submit() at a time."""
        from ltvff import figure_cache

        assert not self._drawings, "drawn() takes the figures of the last submit() first"
        environment = self._drawing_environment() if tasks else None
        for task in tasks:
            tmp = temporary_beside(task.path, suffix=".png")
            figure_key = None
            if environment is not None and task.module == FIGURES:
                figure_key = figure_cache.key(environment, figure_cache.payload(task))
            if figure_key is not None and figure_cache.copy_kept(figure_key, tmp):
                self._copied.add(len(self._drawings))
            self._drawings.append((task, tmp, figure_key))
        if self._worker is not None and self._to_draw():
            try:
                self._connection.send(self._to_draw())
            except OSError:  # the worker is gone (killed, or failed to start): draw here
                self._worker = None

    def _drawing_environment(self) -> bytes | None:
        """The worker's drawing environment, which it tells first (None without a worker)."""
        if self._environment is None and self._worker is not None:
            try:
                self._environment = self._connection.recv()
            except (EOFError, OSError):  # the worker is gone: the figures are drawn here
                self._worker = None
        return self._environment

    def _to_draw(self) -> list[Drawing]:
        return [d for i, d in enumerate(self._drawings) if i not in self._copied]

    def drawn(self) -> list[Path]:
        """The files of the tasks submitted, in task order, moved into place once all are
        drawn; else the first error of a drawing, raised once the others are drawn."""
        if not self._drawings:
            return []
        to_draw = self._to_draw()
        answers: list[Answer] = []
        if to_draw and self._worker is not None:
            try:
                answers = self._connection.recv()
            except (EOFError, OSError):  # the worker died while drawing: draw them here
                self._worker = None
        if to_draw and self._worker is None:
            answers = [_draw(*drawing) for drawing in to_draw]
        for ok, error in answers:
            if not ok:
                raise error
        for task, tmp, _ in self._drawings:
            try:
                publish(tmp, task.path)
            except OSError as exc:
                raise _naming(exc, task.path) from None
        drawings, self._drawings, self._copied = self._drawings, [], set()
        return [task.path for task, _, _ in drawings]

    def draw(self, tasks: Sequence[FigureTask]) -> list[Path]:
        """submit() the tasks and wait until they are drawn()."""
        self.submit(tasks)
        return self.drawn()

    def close(self) -> None:
        """Stop the worker (idle once drawn() has returned: no figure is cut short) and remove
        the temporary files of figures not moved into place."""
        worker, self._worker = self._worker, None
        if worker is not None:
            self._connection.close()
            worker.terminate()
            worker.join()
        drawings, self._drawings = self._drawings, []
        for _, tmp, _ in drawings:
            tmp.unlink(missing_ok=True)
