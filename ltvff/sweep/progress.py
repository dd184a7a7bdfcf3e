"""Progress of a sweep: a live line on a terminal, a line per tenth of the runs otherwise."""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO


class SweepProgress:
    """Counts rows as they arrive and shows runs done, failures, rate and time left."""

    def __init__(self, total: int, enabled: bool | None = None, stream: TextIO | None = None):
        self.stream = stream or sys.stderr
        self.live = self.stream.isatty() if enabled is None else enabled and self.stream.isatty()
        self.quiet = enabled is False
        self.total = total
        self.done = 0
        self.not_ok = 0
        self.started = time.perf_counter()
        self._step = max(1, total // 10)

    def update(self, row: dict[str, Any]) -> None:
        """One more row."""
        self.done += 1
        self.not_ok += row.get("status") != "ok"
        if self.quiet or not (self.live or self.done % self._step == 0):
            return
        elapsed = time.perf_counter() - self.started
        rate = self.done / max(elapsed, 1e-9)
        left = (self.total - self.done) / rate
        text = (
            f"{self.done}/{self.total} runs, {self.not_ok} not ok, {rate:.1f} runs/s, "
            f"{left:.0f} s left"
        )
        self.stream.write(f"\r{text}   " if self.live else f"{text}\n")
        self.stream.flush()

    def finish(self) -> None:
        """End the live line."""
        if self.live and self.done and not self.quiet:
            self.stream.write("\n")
            self.stream.flush()
