"""Recording speed: 1e6 samples of 3 signals into an .rrd, in the engine's 4096-sample chunks.

    pytest benchmarks/test_recording_speed.py      # ~15 s; target about 1 s a recording

The recording alone (chunks handed to the logger, flush and file close included) and a whole
run with the recording, against the same run without it.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from blocks import Diagram, System
from blocks.system import DEFAULT_CHUNK
from ltvff.recording import RerunRecording

SAMPLES = 1_000_000
SIGNALS = ("a.y", "b.y", "c.y")
TARGET_S = 1.0
LIMIT_S = 3.0  # fail only well beyond the target: a loaded machine is not a regression


@pytest.fixture(scope="module")
def system() -> System:
    """Three sine sources at Ts = 1e-4 s: three width-1 logged signals."""
    d = Diagram("three_sines")
    for i, name in enumerate(("a", "b", "c")):
        d.add(name, "sine", frequency_hz=10.0 * (i + 1))
    return d.build(Ts=1e-4)


def fastest(
    benchmark: Any, run: Callable[[], Any], capsys: pytest.CaptureFixture[str], what: str
) -> float | None:
    """Time `run` over three rounds; print and return the fastest (None with benchmarks off)."""
    benchmark.pedantic(run, rounds=3, iterations=1, warmup_rounds=1)
    if benchmark.stats is None:
        return None
    best = benchmark.stats.stats.min
    with capsys.disabled():
        print(f"\n{what}: {best:.3f} s for {SAMPLES:.0e} samples x {len(SIGNALS)} signals")
    return best


def test_recording_one_million_samples_of_three_signals(
    benchmark: Any, system: System, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    values = np.random.default_rng(0).standard_normal((SAMPLES, len(SIGNALS)))
    t = np.arange(SAMPLES) * system.Ts
    starts = range(0, SAMPLES, DEFAULT_CHUNK)
    names = itertools.count()

    def record() -> None:
        recording = RerunRecording(tmp_path / f"r{next(names)}.rrd")
        recording.start(system, SAMPLES)
        for a in starts:
            part = values[a : a + DEFAULT_CHUNK]
            recording.chunk(
                t[a : a + DEFAULT_CHUNK], {s: part[:, i] for i, s in enumerate(SIGNALS)}
            )
        recording.finish()

    best = fastest(benchmark, record, capsys, "recording alone")
    assert best is None or best < LIMIT_S, f"{best:.2f} s, target {TARGET_S} s"


def test_a_run_with_its_recording(
    benchmark: Any, system: System, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    names = itertools.count()
    plain = min(
        system.run(samples=SAMPLES, progress=False).metadata["timing"]["run_s"] for _ in range(3)
    )

    def run() -> None:
        system.run(
            samples=SAMPLES,
            progress=False,
            loggers=[RerunRecording(tmp_path / f"r{next(names)}.rrd")],
        )

    best = fastest(benchmark, run, capsys, f"run with recording (the loop alone: {plain:.3f} s)")
    assert best is None or best - plain < LIMIT_S
