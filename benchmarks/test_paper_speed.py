"""The full paper loop per sample: the engine against the same loop fused by hand."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

from benchmarks.paper_loop import LOGGED, fused_arguments, paper_system, run_fused
from blocks import System
from ltvff.metrics import write_json

SAMPLES = 3400  # the paper's 0.34 s at 0.1 ms
ROUNDS = 20
RESULTS = "benchmarks/results/paper_speed.json"


@pytest.fixture(scope="module")
def system() -> System:
    return paper_system()


def test_hand_loop_computes_what_the_engine_computes(system: System) -> None:
    engine = system.run(samples=SAMPLES, progress=False)
    fused = run_fused(fused_arguments(system), SAMPLES)
    for column, name in enumerate(LOGGED):
        scale = np.max(np.abs(engine[name]))
        np.testing.assert_allclose(fused[:, column], engine[name], rtol=0, atol=1e-12 * scale)


def test_engine_paper_loop(benchmark: Any, system: System) -> None:
    benchmark.group = "paper loop, 3400 samples"
    benchmark.pedantic(lambda: system.run(samples=SAMPLES, progress=False), rounds=ROUNDS)


def test_handwritten_paper_loop(benchmark: Any, system: System) -> None:
    benchmark.group = "paper loop, 3400 samples"
    arguments = fused_arguments(system)
    run_fused(arguments, 10)
    benchmark.pedantic(lambda: run_fused(arguments, SAMPLES), rounds=ROUNDS)


def test_report_paper_loop_ratio(
    request: pytest.FixtureRequest, system: System, capsys: pytest.CaptureFixture[str]
) -> None:
    """Per-sample times of both loops (fastest of repeated runs) and their ratio, into results/."""
    import time

    def fastest(run: Any) -> float:
        times = []
        for _ in range(ROUNDS):
            started = time.perf_counter()
            run()
            times.append(time.perf_counter() - started)
        return min(times) / SAMPLES * 1e9

    arguments = fused_arguments(system)
    run_fused(arguments, 10)
    hand = fastest(lambda: run_fused(arguments, SAMPLES))
    engine = (
        min(
            system.run(samples=SAMPLES, progress=False).metadata["timing"]["run_s"]
            for _ in range(ROUNDS)
        )
        / SAMPLES
        * 1e9
    )  # the loop alone, as metrics.json's run_s
    numbers = {
        "engine_ns_per_sample": engine,
        "handwritten_ns_per_sample": hand,
        "ratio": engine / hand,
        "samples": SAMPLES,
    }
    write_json(request.config.rootpath / RESULTS, numbers)
    with capsys.disabled():
        print("\npaper loop, ns per sample:", json.dumps(numbers))
