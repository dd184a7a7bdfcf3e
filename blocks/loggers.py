"""Loggers receive each chunk of a run; the progress bar is one of them."""

from __future__ import annotations

import sys
import time
from typing import TYPE_CHECKING, Protocol, TextIO

import numpy as np

if TYPE_CHECKING:
    from .system import System


class Logger(Protocol):
    """What a run hands its chunks to: results files, rerun recordings, progress bars.

    start/finish bracket one call of Simulator.advance (System.run is one such call), or
    for a simulator's own loggers (system.simulator(loggers=...)) every advance until
    Simulator.close().
    """

    def start(self, system: System, samples: int) -> None:
        """Called once before the first chunk, with the number of samples to come (0 when
        unknown: a simulator's own loggers)."""

    def chunk(self, t: np.ndarray, signals: dict[str, np.ndarray]) -> None:
        """Called after each chunk with its time vector and logged signals (read-only arrays,
        valid after the call: copy only to change them)."""

    def finish(self) -> None:
        """Called once when the run ends, normally or not."""


class ProgressBar:
    """A one-line bar on a terminal, shown once the run is expected to last over `after_s`."""

    def __init__(
        self, stream: TextIO | None = None, after_s: float = 2.0, force: bool = False
    ) -> None:
        self.stream = stream or sys.stderr
        self.after_s = after_s
        self.force = force
        self.total = 0
        self.done = 0
        self.started = 0.0
        self.shown = False

    def start(self, system: System, samples: int) -> None:
        self.total, self.done, self.started, self.shown = samples, 0, time.perf_counter(), False

    def chunk(self, t: np.ndarray, signals: dict[str, np.ndarray]) -> None:
        self.done += t.shape[0]
        elapsed = time.perf_counter() - self.started
        expected = elapsed / max(self.done, 1) * self.total
        if not self.shown and (self.force or expected > self.after_s):
            self.shown = True
        if self.shown:
            fraction = self.done / max(self.total, 1)
            bar = "#" * int(30 * fraction)
            left = max(expected - elapsed, 0.0)
            self.stream.write(f"\r[{bar:<30}] {100 * fraction:5.1f}%  {left:6.1f} s left ")
            self.stream.flush()

    def finish(self) -> None:
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()


def default_progress(enabled: bool | None) -> list[Logger]:
    """A progress bar when asked, or by default when standard error is a terminal."""
    if enabled is None:
        enabled = sys.stderr.isatty()
    return [ProgressBar()] if enabled else []
