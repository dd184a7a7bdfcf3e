"""The full paper loop per sample: the engine against the same loop fused by hand with the
kernels' helpers (benchmarks.paper_loop) and against the loop written for the benchmark alone
(benchmarks.independent_loop), at the default 4 RK4 substeps and at 1; and the rows of the
loop's speed table (issue 12): the spec as shipped, and 1 substep with 2 display points. Each
engine run is a first run of its numbers (the feedforward's memo empty; the ratios and the
table), and at each substeps also a run reading the memo its previous run filled (warm)."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from benchmarks.independent_loop import constants, run_independent
from benchmarks.paper_loop import (
    LOGGED,
    PAPER,
    fused_arguments,
    fused_memo,
    paper_system,
    run_fused,
)
from blocks import System, load_spec
from ltvff.metrics import write_json
from ltvff.study import SECTIONS

SAMPLES = 3400  # the paper's 0.34 s at 0.1 ms
ROUNDS = 40
RESULTS = "benchmarks/results/paper_speed.json"
SUBSTEPS = (4, 1)  # the feedforward's RK4 steps per sample: the default, and one
FAST = ("blocks.ff.substeps=1", "blocks.plant.display_points=2", f"sim.log={list(LOGGED)}")
# How close the independent loop comes, relative to each signal's peak: err = y_d - y is the
# difference of two 3 cm positions, rounded to 3.5e-18 m (8e-9 of its 0.42 nm peak), and u_fb
# is the PID of it; u_ff depends on neither.
AGREEMENT = {"err.y": 1e-7, "ff.u": 1e-9, "fb.u": 1e-7}
TABLE = {  # the loop's rows of the speed table: the spec's overrides
    "spec_as_shipped": (),  # 4 substeps, 21 display points, the spec's 9 logged signals
    "one_substep_2_points_3_signals": FAST,
    "the_same_with_ff_none": (*FAST[1:], 'blocks.ff.type="ff_none"'),
}
TABLE_TARGETS_NS = {  # issue 12's targets for those rows [ns per sample]
    "spec_as_shipped": 600.0,
    "one_substep_2_points_3_signals": 350.0,
    "the_same_with_ff_none": 200.0,
}
RATIO_TARGETS = {"engine_over_handwritten": 1.15, "engine_over_independent": 1.2}


@pytest.fixture(scope="module")
def systems() -> dict[int, System]:
    """The paper loop logging err, u_ff and u_fb, by RK4 substeps of the feedforward."""
    return {n: paper_system(overrides=(f"blocks.ff.substeps={n}",)) for n in SUBSTEPS}


@pytest.fixture(scope="module")
def system(systems: dict[int, System]) -> System:
    return systems[4]


def test_hand_loop_computes_what_the_engine_computes(system: System) -> None:
    engine = system.run(samples=SAMPLES, progress=False)
    fused = run_fused(fused_arguments(system), SAMPLES)
    for column, name in enumerate(LOGGED):
        scale = np.max(np.abs(engine[name]))
        np.testing.assert_allclose(fused[:, column], engine[name], rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("substeps", SUBSTEPS)
def test_independent_loop_computes_what_the_engine_computes(
    systems: dict[int, System], substeps: int
) -> None:
    """Physics from scipy and plain arithmetic: the engine's numbers, to rounding."""
    system = systems[substeps]
    engine = system.run(samples=SAMPLES, progress=False)
    independent = run_independent(constants(system), SAMPLES)
    for column, name in enumerate(LOGGED):
        atol = AGREEMENT[name] * np.max(np.abs(engine[name]))
        np.testing.assert_allclose(
            independent[:, column], engine[name], rtol=0, atol=atol, err_msg=name
        )


def _empty_memos(system: System) -> None:
    """The system's memos (Block.memo_params) emptied: its next run is a first run."""
    for slot in system.layout.memo_slots:
        system.layout.kernel_arrays[slot][...] = np.nan


def test_engine_paper_loop(benchmark: Any, system: System) -> None:
    benchmark.group = "paper loop, 3400 samples"
    run = lambda: system.run(samples=SAMPLES, progress=False)  # noqa: E731
    benchmark.pedantic(run, setup=lambda: _empty_memos(system), rounds=ROUNDS)


def test_handwritten_paper_loop(benchmark: Any, system: System) -> None:
    benchmark.group = "paper loop, 3400 samples"
    arguments = fused_arguments(system)
    memo = fused_memo(arguments, SAMPLES)
    run_fused(arguments, 10)
    benchmark.pedantic(
        lambda: run_fused(arguments, SAMPLES, memo), setup=lambda: memo.fill(np.nan), rounds=ROUNDS
    )


def test_independent_paper_loop(benchmark: Any, system: System) -> None:
    benchmark.group = "paper loop, 3400 samples"
    loop_constants = constants(system)
    run_independent(loop_constants, 10)
    benchmark.pedantic(lambda: run_independent(loop_constants, SAMPLES), rounds=ROUNDS)


def _engine(system: System, warm: bool = False) -> Callable[[], float]:
    """A run of the engine's loop alone [s]: run_s, as metrics.json reports it. A first run of
    these numbers: the feedforward's memo (Block.memo_params) emptied before it, as a single
    `ltvff run` finds it; `warm`: the memo the previous run filled, as the runs of a sweep
    over the law's own numbers (or the laws of a comparison) read it."""

    def run() -> float:
        if not warm:
            _empty_memos(system)
        return system.run(samples=SAMPLES, progress=False).metadata["timing"]["run_s"]

    return run


def _timed(run: Callable[[], Any], before: Callable[[], Any] = lambda: None) -> Callable[[], float]:
    """A timed call of `run` [s], after an untimed call of `before`."""

    def timed() -> float:
        before()
        started = time.perf_counter()
        run()
        return time.perf_counter() - started

    return timed


def _handwritten(arguments: tuple) -> Callable[[], float]:
    """A timed run of the hand loop, its memo emptied before it (as the engine's, _engine)."""
    memo = fused_memo(arguments, SAMPLES)
    return _timed(lambda: run_fused(arguments, SAMPLES, memo), lambda: memo.fill(np.nan))


def _fastest(runs: dict[str, Callable[[], float]]) -> dict[str, float]:
    """ns per sample of each run, the fastest of ROUNDS, the runs taking turns (so that a busy
    moment of the machine slows all of them)."""
    best = dict.fromkeys(runs, np.inf)
    for _ in range(ROUNDS):
        for name, run in runs.items():
            best[name] = min(best[name], run())
    return {name: seconds / SAMPLES * 1e9 for name, seconds in best.items()}


def test_report_paper_loop_ratio(
    request: pytest.FixtureRequest,
    systems: dict[int, System],
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Per-sample times of the engine and of both baselines by substeps, their ratios, and
    the table's rows, into results/."""
    runs: dict[str, Callable[[], float]] = {}
    for n, system in systems.items():
        arguments, loop_constants = fused_arguments(system), constants(system)
        run_fused(arguments, 10)
        run_independent(loop_constants, 10)
        runs[f"engine_{n}"] = _engine(system)
        runs[f"engine_warm_{n}"] = _engine(system, warm=True)
        runs[f"handwritten_{n}"] = _handwritten(arguments)
        runs[f"independent_{n}"] = _timed(lambda c=loop_constants: run_independent(c, SAMPLES))
    for row, overrides in TABLE.items():
        spec = load_spec(PAPER, extra_sections=SECTIONS).with_overrides(list(overrides))
        runs[row] = _engine(spec.build())
    ns = _fastest(runs)
    numbers: dict[str, Any] = {
        f"{n}_substeps": {
            "engine_ns_per_sample": ns[f"engine_{n}"],
            "engine_warm_memo_ns_per_sample": ns[f"engine_warm_{n}"],
            "handwritten_ns_per_sample": ns[f"handwritten_{n}"],
            "independent_ns_per_sample": ns[f"independent_{n}"],
            "engine_over_handwritten": ns[f"engine_{n}"] / ns[f"handwritten_{n}"],
            "engine_over_independent": ns[f"engine_{n}"] / ns[f"independent_{n}"],
        }
        for n in SUBSTEPS
    }
    numbers["table_ns_per_sample"] = {row: ns[row] for row in TABLE}
    numbers["targets"] = {"table_ns_per_sample": TABLE_TARGETS_NS, **RATIO_TARGETS}
    numbers["meets_targets"] = all(ns[row] <= TABLE_TARGETS_NS[row] for row in TABLE) and all(
        numbers[f"{n}_substeps"][ratio] <= bound
        for n in SUBSTEPS
        for ratio, bound in RATIO_TARGETS.items()
    )
    numbers["samples"] = SAMPLES
    write_json(request.config.rootpath / RESULTS, numbers)
    with capsys.disabled():
        print("\npaper loop, ns per sample:", json.dumps(numbers, indent=1))
