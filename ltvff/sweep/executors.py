"""Where a sweep's runs execute: this process, a pool of local processes, or a Dask cluster.

Each executor yields one row per run as the runs finish (in any order). A run whose worker
dies is retried once on its own; if its worker dies again it is recorded as lost. Local
workers take runs in batches of about BATCH_S of work, so that handing a run over costs little
beside a run of a few milliseconds, and smaller ones at the end, so that they finish together.
"""

from __future__ import annotations

import contextlib
import logging
import math
import multiprocessing
import os
import queue
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from typing import Any, Protocol

import threadpoolctl

from blocks import BuildError
from blocks.system import versions

from .plan import PlannedRun
from .store import spec_digest
from .worker import SweepBase, empty_row, run_one

PARENT_CHECK_S = 0.5
BATCH_S = 0.05  # of runs per task handed to a local worker, by the runs finished so far
MAX_BATCH = 64
TASKS_PER_WORKER = 2  # in flight: a worker finishing a task finds the next one waiting
LOST = "worker lost: its process died during this run (killed, out of memory or crashed)"


class Executor(Protocol):
    """Runs planned runs and yields their rows as they finish."""

    workers: int

    def run(self, base: SweepBase, runs: Sequence[PlannedRun]) -> Iterator[dict[str, Any]]:
        """Rows of `runs`, in the order they finish."""
        ...


class InProcess:
    """Every run in this process, one after the other (debugging, or one core)."""

    workers = 1

    def run(self, base: SweepBase, runs: Sequence[PlannedRun]) -> Iterator[dict[str, Any]]:
        for run in runs:
            yield run_one(base, run)


_RESIDENT: dict[str, SweepBase] = {}  # a Dask worker's base of the sweep it runs


def run_resident(base: SweepBase, run: PlannedRun) -> dict[str, Any]:
    """run_one in the base this process already holds for the same sweep, with the systems it
    built for earlier runs (each Dask task brings its own copy of the base)."""
    key = f"{spec_digest(base.spec.data, base.mode)} {base.spec.overrides!r} {base.save_to}"
    if key not in _RESIDENT:
        _RESIDENT.clear()
        _RESIDENT[key] = base
    return run_one(_RESIDENT[key], run)


def _exit_with_parent(parent: int) -> None:
    """End this worker once its parent is gone (killed -9: no one would ever read its rows)."""
    while os.getppid() == parent:
        time.sleep(PARENT_CHECK_S)
    os._exit(1)


def _start_worker(forked: bool) -> None:
    """A worker's set-up: Ctrl-C left to the parent, an end with it, one BLAS thread."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops the sweep, not each worker
    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True).start()
    if not forked:  # a forked worker has the parent's limit (one_blas_thread)
        threadpoolctl.threadpool_limits(1)


@contextlib.contextmanager
def one_blas_thread(forking: bool) -> Iterator[None]:
    """One BLAS thread per worker while a pool runs: the pools of OpenBLAS threads of several
    processes spin on the same cores and made every run 3x slower (the runs' matrices are
    small anyway). Workers forked from this process inherit the limit when it is set here,
    before they start: setting it in a forked worker starts OpenBLAS's thread pools there
    again (a fork stops them), and their threads spin as they start (2^28 cycles by default,
    0.1 s each: a fifth of a 200-run sweep's time on two cores). Spawned workers set their own."""
    if not forking:
        yield
        return
    with threadpoolctl.threadpool_limits(1):
        yield


def _serve(connection: Connection, base: SweepBase, forked: bool) -> None:
    """A local worker's life: the runs of each task it is handed, their rows sent back, until
    it is told to stop (None) or its parent is gone. Tasks are read as they arrive, by a
    thread of their own: a parent handing over a task larger than the pipe holds never waits
    on a worker that waits for it to read rows."""
    _start_worker(forked)
    tasks: queue.SimpleQueue[list[PlannedRun] | None] = queue.SimpleQueue()
    threading.Thread(target=_receive, args=(connection, tasks), daemon=True).start()
    with contextlib.suppress(OSError):  # the parent is gone: no one reads the rows
        while (runs := tasks.get()) is not None:
            connection.send([run_one(base, run) for run in runs])


def _receive(connection: Connection, tasks: queue.SimpleQueue[list[PlannedRun] | None]) -> None:
    """Every task handed to this worker, in order, then None (told to stop, or no parent)."""
    with contextlib.suppress(EOFError, OSError):
        while (runs := connection.recv()) is not None:
            tasks.put(runs)
    tasks.put(None)


def batch_size(paces: Iterable[float], remaining: int | None = None, workers: int = 1) -> int:
    """Runs per task: about BATCH_S of work at the median of the seconds per run of recent
    runs, `paces` (1 before any has finished), and no more than a share of the `remaining`
    runs for each task the `workers` hold, so that the last tasks are short and the workers
    finish together."""
    times = sorted(pace for pace in paces if math.isfinite(pace))
    if not times:
        return 1
    size = max(1, min(MAX_BATCH, int(BATCH_S / max(times[len(times) // 2], 1e-6))))
    if remaining is None:
        return size
    return max(1, min(size, math.ceil(remaining / (TASKS_PER_WORKER * workers))))


def _context() -> multiprocessing.context.BaseContext:
    """fork on Linux: workers start at once with the parent's compiled loops. Elsewhere spawn
    (fork is unsafe on macOS, absent on Windows): workers load the loops from the disk cache."""
    return multiprocessing.get_context("fork" if sys.platform.startswith("linux") else "spawn")


class _Worker:
    """A local worker process and the tasks handed to it that it has not answered yet, oldest
    first: each its runs, and whether it is a suspect's, run alone."""

    def __init__(self, context: multiprocessing.context.BaseContext, base: SweepBase) -> None:
        self.connection, theirs = context.Pipe()
        forked = context.get_start_method() == "fork"
        self.process = context.Process(target=_serve, args=(theirs, base, forked), daemon=True)
        self.process.start()
        theirs.close()  # the worker's end: a worker that dies closes it, and a read sees it
        self.tasks: deque[tuple[list[PlannedRun], bool]] = deque()

    def hand(self, runs: list[PlannedRun], alone: bool) -> None:
        """Hand `runs` over as one task (a worker that is gone leaves it unanswered)."""
        self.tasks.append((runs, alone))
        with contextlib.suppress(OSError):
            self.connection.send(runs)

    def answers(self) -> Iterator[list[dict[str, Any]]]:
        """The rows of the tasks it has answered so far, oldest first; stops early when the
        worker has died (its other tasks unanswered)."""
        while self.tasks and self.connection.poll():
            try:
                rows = self.connection.recv()
            except (EOFError, OSError):
                return
            self.tasks.popleft()
            yield rows

    def stop(self) -> None:
        """Tell the process to end once it has nothing left to do (it may be gone already)."""
        with contextlib.suppress(OSError):
            self.connection.send(None)
        self.connection.close()


class Processes:
    """A pool of local worker processes (default: one per core), each holding a bounded number
    of tasks (runs handed over together) so that rows stream back, and a dead worker costs only
    the runs it held: each is run again alone on a new worker, and is lost if that one dies too.
    The parent hands tasks over and reads rows on pipes, one per worker, from one thread."""

    def __init__(self, workers: int | None = None) -> None:
        if workers is not None and (isinstance(workers, bool) or workers < 1):
            raise BuildError(
                f"must be a positive number of processes, got {workers!r}", "--workers"
            )
        self.workers = workers or os.cpu_count() or 1

    def run(self, base: SweepBase, runs: Sequence[PlannedRun]) -> Iterator[dict[str, Any]]:
        versions()  # looked up here once, not by each forked worker at its first run
        context = _context()
        with one_blas_thread(context.get_start_method() == "fork"):
            yield from self._pooled(context, base, runs)

    def _pooled(
        self,
        context: multiprocessing.context.BaseContext,
        base: SweepBase,
        runs: Sequence[PlannedRun],
    ) -> Iterator[dict[str, Any]]:
        work = _Work(deque(runs), self.workers, lambda: _Worker(context, base))
        pool = [work.new_worker() for _ in range(min(self.workers, len(runs)))]
        try:
            for worker in pool:
                work.feed(worker)
            while busy := [worker for worker in pool if worker.tasks]:
                wait([handle for w in busy for handle in (w.connection, w.process.sentinel)])
                for i, worker in enumerate(pool):
                    pool[i], rows = work.collected(worker)
                    yield from rows
        except BaseException:
            for worker in pool:
                worker.process.terminate()  # an interrupt stops their runs too
            _join(pool)
            raise
        for worker in pool:
            worker.stop()
        _join(pool)  # ending together


@dataclass
class _Work:
    """The runs of a local pool still to hand over (pending; suspects: in a task of a worker
    that died, run alone) and the seconds of the latest runs, which size the tasks."""

    pending: deque[PlannedRun]
    workers: int
    new_worker: Callable[[], _Worker]
    suspects: deque[PlannedRun] = field(default_factory=deque)
    paces: deque[float] = field(default_factory=lambda: deque(maxlen=MAX_BATCH))

    def collected(self, worker: _Worker) -> tuple[_Worker, list[dict[str, Any]]]:
        """The rows `worker` has sent, and the worker to hand the next tasks (fed already,
        before the rows are read): itself, or a new one when it has died (its runs lost or
        suspects)."""
        rows = [row for answer in worker.answers() for row in answer]
        self.paces.extend(row["total_s"] for row in rows)
        if not worker.process.is_alive():
            rows += _unanswered(worker, self.suspects)
            worker = self.new_worker()
        self.feed(worker)
        return worker, rows

    def feed(self, worker: _Worker) -> None:
        """Hand `worker` a suspect alone when it holds nothing, else the next runs, up to
        TASKS_PER_WORKER tasks (none beside a suspect's)."""
        if self.suspects and not worker.tasks:
            worker.hand([self.suspects.popleft()], alone=True)
            return
        pending = self.pending
        while pending and len(worker.tasks) < TASKS_PER_WORKER and not _holds_suspect(worker):
            size = batch_size(self.paces, len(pending), self.workers)
            worker.hand([pending.popleft() for _ in range(min(size, len(pending)))], alone=False)


def _holds_suspect(worker: _Worker) -> bool:
    return any(alone for _, alone in worker.tasks)


def _unanswered(worker: _Worker, suspects: deque[PlannedRun]) -> list[dict[str, Any]]:
    """The tasks a dead worker held: a suspect's run is lost (its row), the others' runs are
    suspects."""
    lost = [empty_row(runs[0], "lost", LOST) for runs, alone in worker.tasks if alone]
    suspects.extend(run for runs, alone in worker.tasks if not alone for run in runs)
    worker.tasks.clear()
    worker.process.join()
    return lost


def _join(pool: Iterable[_Worker]) -> None:
    for worker in pool:
        worker.process.join()


class Dask:
    """Runs on a Dask distributed cluster: `address` of its scheduler, or "local" for a
    LocalCluster of `workers` single-threaded processes on this machine."""

    def __init__(self, address: str, workers: int | None = None, timeout_s: float = 10.0) -> None:
        try:
            import dask.distributed  # noqa: F401
        except ImportError:
            raise BuildError(
                "Dask is not installed: pip install 'ltvff[dask]' (dask[distributed])", "--dask"
            ) from None
        self.address = address
        self.workers = workers or os.cpu_count() or 1
        self.timeout_s = timeout_s

    def _client(self) -> Any:
        from dask.distributed import Client, LocalCluster

        if self.address == "local":
            cluster = LocalCluster(
                n_workers=self.workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=":0",  # any free port: several sweeps may run at once
                silence_logs=logging.ERROR,
            )
            return Client(cluster)
        try:
            return Client(self.address, timeout=self.timeout_s)
        except (OSError, TimeoutError) as exc:
            raise BuildError(
                f"cannot reach the Dask scheduler at {self.address!r}: {exc}", "--dask"
            ) from None

    def run(self, base: SweepBase, runs: Sequence[PlannedRun]) -> Iterator[dict[str, Any]]:
        from dask.distributed import as_completed

        client = self._client()
        try:
            if self.address != "local":
                self.workers = max(len(client.scheduler_info().get("workers", {})), 1)
            # the base travels with each task (a few kB): scattered once, it would be lost
            # with the first worker that dies, and every run still to come with it
            futures = {client.submit(run_resident, base, run, pure=False): run for run in runs}
            for future in as_completed(futures):
                run = futures[future]
                try:
                    yield future.result()
                except (
                    Exception
                ) as exc:  # KilledWorker, transport errors: recorded, the sweep goes on
                    lost = type(exc).__name__ == "KilledWorker"
                    yield empty_row(run, "lost" if lost else "failed", f"{LOST if lost else exc}")
                future.release()
        finally:
            cluster = client.cluster
            client.close()
            if self.address == "local" and cluster is not None:
                cluster.close()
