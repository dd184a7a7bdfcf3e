"""Where a sweep's runs execute: this process, a pool of local processes, or a Dask cluster.

Each executor yields one row per run as the runs finish (in any order). A run whose worker
dies is retried once on its own; if its worker dies again it is recorded as lost. Local
workers take runs in batches of about BATCH_S of work, so that handing a run over costs little
beside a run of a few milliseconds, and smaller ones at the end, so that they finish together.
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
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


_WORKER_BASE: SweepBase | None = None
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


def _start_worker(base: SweepBase) -> None:
    global _WORKER_BASE
    _WORKER_BASE = base
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops the sweep, not each worker
    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True).start()
    # One BLAS thread per worker: the pools of OpenBLAS threads of several processes spin on
    # the same cores and made every run 3x slower (the runs' matrices are small anyway).
    threadpoolctl.threadpool_limits(1)


def _run_in_worker(runs: list[PlannedRun]) -> list[dict[str, Any]]:
    assert _WORKER_BASE is not None
    return [run_one(_WORKER_BASE, run) for run in runs]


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


class Processes:
    """A pool of local worker processes (default: one per core), a bounded number of runs in
    flight so that rows stream back and a dead worker costs only the runs it held."""

    def __init__(self, workers: int | None = None) -> None:
        if workers is not None and (isinstance(workers, bool) or workers < 1):
            raise BuildError(
                f"must be a positive number of processes, got {workers!r}", "--workers"
            )
        self.workers = workers or os.cpu_count() or 1

    def run(self, base: SweepBase, runs: Sequence[PlannedRun]) -> Iterator[dict[str, Any]]:
        pending: deque[PlannedRun] = deque(runs)
        suspects: deque[PlannedRun] = deque()  # in flight when a worker died: rerun alone
        versions()  # looked up here once, not by each forked worker at its first run
        while pending or suspects:
            others = set(multiprocessing.active_children())
            pool = ProcessPoolExecutor(
                self.workers, mp_context=_context(), initializer=_start_worker, initargs=(base,)
            )
            try:
                yield from self._drain(pool, pending, suspects)
            except BaseException:
                pool.shutdown(wait=False, cancel_futures=True)
                for child in set(multiprocessing.active_children()) - others:
                    child.terminate()  # the pool's workers: an interrupt stops their runs too
                raise
            pool.shutdown(wait=True)

    def _drain(
        self,
        pool: ProcessPoolExecutor,
        pending: deque[PlannedRun],
        suspects: deque[PlannedRun],
    ) -> Iterator[dict[str, Any]]:
        """Run until the queues are empty or the pool breaks (a worker died)."""
        in_flight: dict[Future[list[dict[str, Any]]], tuple[list[PlannedRun], bool]] = {}
        paces: deque[float] = deque(maxlen=MAX_BATCH)  # total_s of the latest runs
        broken, tasks = False, TASKS_PER_WORKER * self.workers
        while in_flight or (not broken and (pending or suspects)):
            if not broken and not in_flight and suspects:  # a suspect runs on its own
                broken = not self._submit(pool, suspects, 1, in_flight, alone=True)
            while not broken and not suspects and pending and len(in_flight) < tasks:
                size = batch_size(paces, len(pending), self.workers)
                broken = not self._submit(pool, pending, size, in_flight, alone=False)
            if not in_flight:
                break
            done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
            for future in done:
                runs, alone = in_flight.pop(future)
                try:
                    rows = future.result()
                except BrokenProcessPool:
                    broken = True
                    if alone:
                        yield empty_row(runs[0], "lost", LOST)
                    else:
                        suspects.extend(runs)
                    continue
                paces.extend(row["total_s"] for row in rows)
                yield from rows

    @staticmethod
    def _submit(
        pool: ProcessPoolExecutor,
        queue: deque[PlannedRun],
        size: int,
        in_flight: dict[Future[list[dict[str, Any]]], tuple[list[PlannedRun], bool]],
        alone: bool,
    ) -> bool:
        """Hand the next `size` runs of `queue` to the pool as one task; False (runs kept) if
        the pool has broken."""
        runs = [queue.popleft() for _ in range(min(size, len(queue)))]
        try:
            in_flight[pool.submit(_run_in_worker, runs)] = (runs, alone)
        except BrokenProcessPool:
            queue.extendleft(reversed(runs))
            return False
        return True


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
