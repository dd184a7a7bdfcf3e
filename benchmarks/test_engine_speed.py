"""Engine speed: the representative loop (benchmarks/representative.py) in the engine, by hand
and in python-control; cold start and cold compile in fresh subprocesses; the cost of checking
every signal and state for NaN/Inf at every sample.

    pytest benchmarks            # ~40 s; the numbers go to benchmarks/results/engine_speed.json

The per-sample times are the fastest of the rounds (the least disturbed by other load); the
medians are recorded beside them.
"""

from __future__ import annotations

import copy
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from benchmarks.paper_loop import paper_system
from benchmarks.representative import (
    LOGGED,
    RepresentativeDesign,
    build_system,
    controller_transfer_function,
    flexible_plant,
    frozen_spectral_radius,
    python_control_loop,
    realise,
    representative_design,
    run_handwritten,
    run_python_control,
    tustin,
    zoh,
)
from blocks import System
from blocks.codegen import generate_source
from blocks.files import write_text_atomic
from blocks.loop_cache import load_loop
from blocks.system import versions

SAMPLES = 1_000_000
ROUNDS = 5
RATIO_TARGET = 1.2  # engine / hand-written, per sample
COLD_SAMPLES = 1000
COLD_ROUNDS = 3
COLD_START_TARGET_S = 1.5
COMPILED_S = 1.0  # compile_s above this: compiled (~2.3 s here); below: loaded from disk (~0.2 s)
CONTROL_SAMPLES = 10_000  # python-control takes ~0.7 ms a sample: extrapolate per sample
CHECK_SAMPLES = {"paper": 8192, "representative": 40_960}  # ~10 ms a run: many short rounds,
CHECK_ROUNDS = 60  # so that the fastest of each is one that no other process disturbed
CHECK_TARGET = 1.05  # the per-sample NaN/Inf check: under 5% of the loop
ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).with_name("results") / "engine_speed.json"

COLD_SCRIPT = """
import json, time
started = time.perf_counter()
from benchmarks.representative import build_system, representative_design
imported = time.perf_counter()
system = build_system(representative_design())
built = time.perf_counter()
results = system.run(samples={samples}, progress=False)
assert results.samples == {samples}
print(json.dumps({{
    "import_s": imported - started,
    "design_build_load_s": built - imported,
    "compile_s": system.compile_s,
    "run_s": time.perf_counter() - built,
}}), flush=True)
"""


# --- recording ------------------------------------------------------------------------------


def record(**numbers: Any) -> None:
    """Merge `numbers` into results/engine_speed.json, written atomically (temp file, rename)."""
    try:
        data = json.loads(RESULTS.read_text())
    except (OSError, ValueError):
        data = {}
    data.setdefault("measurements", {}).update(numbers)
    data["machine"] = {"platform": platform.platform(), "cpus": os.cpu_count(), **versions()}
    data["updated"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    write_text_atomic(RESULTS, json.dumps(data, indent=2, sort_keys=True) + "\n")


def show(capsys: pytest.CaptureFixture[str], title: str, rows: list[tuple[str, str]]) -> None:
    """Print a two-column table past pytest's capture."""
    width = max(len(name) for name, _ in rows)
    with capsys.disabled():
        print(f"\n{title}")
        for name, value in rows:
            print(f"  {name:<{width}}  {value}")


def per_sample(benchmark: Any, samples: int) -> dict[str, float] | None:
    """Fastest and median ns per sample of a finished benchmark (None when benchmarks are off)."""
    if benchmark.stats is None:
        return None
    stats = benchmark.stats.stats
    timing = {"min": stats.min / samples * 1e9, "median": stats.median / samples * 1e9}
    benchmark.extra_info.update(samples=samples, ns_per_sample=timing)
    return timing


# --- fixtures -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def design() -> RepresentativeDesign:
    """The numbers shared by every version of the loop."""
    return representative_design()


@pytest.fixture(scope="module")
def system(design: RepresentativeDesign) -> System:
    """The representative diagram, built and compiled once (and cached on disk)."""
    return build_system(design)


@pytest.fixture(scope="module")
def timings() -> dict[str, Any]:
    """Per-sample timings handed from the loop benchmarks to the ratio test."""
    return {}


# --- the design and the honesty of the comparison --------------------------------------------


def test_closed_loop_is_stable_for_every_output_row(design: RepresentativeDesign) -> None:
    """Frozen at any cos(SWEEP t) in [-1, 1], every closed-loop pole is inside the unit circle."""
    radii = [frozen_spectral_radius(design, s) for s in np.linspace(-1.0, 1.0, 41)]
    assert max(radii) < 1.0
    assert design.controller.A.shape == (4, 4) and design.controller.D[0, 0] != 0.0
    assert design.plant_Ad.shape == (12, 12)


def test_design_matches_scipy(design: RepresentativeDesign) -> None:
    """The numpy realisation, Tustin and ZOH agree with scipy.signal's tf2ss and cont2discrete."""
    signal = pytest.importorskip("scipy.signal")
    num, den = controller_transfer_function()
    ours = tustin(realise(num, den), design.Ts)
    theirs = signal.cont2discrete(signal.tf2ss(num, den), design.Ts, method="bilinear")[:4]
    for mine, scipy_matrix in zip(ours, theirs, strict=True):
        np.testing.assert_allclose(mine, scipy_matrix, rtol=1e-9, atol=1e-12)
    A, B = flexible_plant()
    Ad, Bd = zoh(A, B[:, None], design.Ts)
    scipy_ad, scipy_bd = signal.cont2discrete((A, B[:, None], B[None, :], 0.0), design.Ts)[:2]
    np.testing.assert_allclose(Ad, scipy_ad, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(Bd, scipy_bd, rtol=1e-9, atol=1e-18)


def test_engine_equals_handwritten(system: System, design: RepresentativeDesign) -> None:
    """Same arithmetic: the logged signals agree to 1e-12 of their size over all samples."""
    engine = system.run(samples=SAMPLES, progress=False)
    by_hand = run_handwritten(design, SAMPLES)
    for name in LOGGED:
        scale = np.max(np.abs(by_hand[name]))
        assert np.isfinite(scale) and scale > 0
        np.testing.assert_allclose(engine[name], by_hand[name], rtol=1e-12, atol=1e-12 * scale)


# --- the loop benchmarks ----------------------------------------------------------------------


def bench_loop(benchmark: Any, run: Callable[[], Any]) -> dict[str, float] | None:
    """Time one 1e6-sample run of the representative loop, ROUNDS rounds after a warm-up."""
    benchmark.group = "representative loop, 1e6 samples"
    benchmark.pedantic(run, rounds=ROUNDS, iterations=1, warmup_rounds=1)
    return per_sample(benchmark, SAMPLES)


def test_engine_representative_loop(
    benchmark: Any, system: System, timings: dict[str, Any]
) -> None:
    """The engine: System.run(samples=1e6), compiled beforehand; also its loop alone (run_s)."""
    loop_s: list[float] = []

    def run() -> None:
        loop_s.append(system.run(samples=SAMPLES, progress=False).metadata["timing"]["run_s"])

    timings["engine"] = bench_loop(benchmark, run)
    timings["engine_loop"] = {
        "min": min(loop_s) / SAMPLES * 1e9,
        "median": float(np.median(loop_s)) / SAMPLES * 1e9,
    }
    timings["engine_benchmark"] = benchmark


def test_handwritten_representative_loop(
    benchmark: Any, design: RepresentativeDesign, timings: dict[str, Any]
) -> None:
    """The same loop fused by hand in one njit function (allocating its output arrays)."""
    run_handwritten(design, 10)  # compile outside the timing
    timings["handwritten"] = bench_loop(benchmark, lambda: run_handwritten(design, SAMPLES))


def test_engine_to_handwritten_ratio(
    timings: dict[str, Any], capsys: pytest.CaptureFixture[str]
) -> None:
    """Per-sample time of the engine over the hand loop's, for the whole System.run call and
    for its simulation loop alone (run_s); target RATIO_TARGET, recorded, not asserted."""
    engine, by_hand = timings.get("engine"), timings.get("handwritten")
    if engine is None or by_hand is None:
        pytest.skip("needs both loop benchmarks in this run, with benchmarks enabled")
    ratio = {key: engine[key] / by_hand[key] for key in ("min", "median")}
    loop = timings["engine_loop"]
    loop_ratio = {key: loop[key] / by_hand[key] for key in ("min", "median")}
    timings["engine_benchmark"].extra_info["ratio_to_handwritten"] = ratio
    record(
        engine_ns_per_sample=engine,
        handwritten_ns_per_sample=by_hand,
        engine_to_handwritten=ratio,
        ratio_target=RATIO_TARGET,
        ratio_meets_target=ratio["min"] <= RATIO_TARGET,
        engine_loop_ns_per_sample=loop,
        engine_loop_to_handwritten=loop_ratio,
        loop_ratio_meets_target=loop_ratio["min"] <= RATIO_TARGET,
        samples=SAMPLES,
    )
    show(
        capsys,
        "representative loop, ns per sample (fastest / median of rounds)",
        [
            ("engine", f"{engine['min']:7.1f} / {engine['median']:7.1f}"),
            ("hand-written", f"{by_hand['min']:7.1f} / {by_hand['median']:7.1f}"),
            ("ratio", f"{ratio['min']:7.2f} / {ratio['median']:7.2f}  (target {RATIO_TARGET})"),
            ("engine loop", f"{loop['min']:7.1f} / {loop['median']:7.1f}"),
            ("loop ratio", f"{loop_ratio['min']:7.2f} / {loop_ratio['median']:7.2f}"),
        ],
    )


# --- cold start and cold compile ----------------------------------------------------------------


def run_cold(cache_dir: str) -> dict[str, float]:
    """A fresh Python builds the representative diagram and runs COLD_SAMPLES samples: wall
    time from launch to its first result line, and its own breakdown of that time."""
    environment = {
        **os.environ,
        "LTVFF_CACHE_DIR": cache_dir,
        "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
    }
    script = COLD_SCRIPT.format(samples=COLD_SAMPLES)
    started = time.perf_counter()
    with subprocess.Popen(
        [sys.executable, "-c", script],
        cwd=ROOT,
        env=environment,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    ) as child:
        assert child.stdout is not None and child.stderr is not None
        line = child.stdout.readline()
        first_result_s = time.perf_counter() - started
        errors = child.stderr.read()
    assert child.returncode == 0 and line, errors
    return {"first_result_s": first_result_s, **json.loads(line)}


def test_cold_start(benchmark: Any, system: System, capsys: pytest.CaptureFixture[str]) -> None:
    """Wall time to the first result of a new process on a warm disk cache (target 1.5 s)."""
    cache = os.environ["LTVFF_CACHE_DIR"]  # where `system` was just compiled
    benchmark.group = "cold start, 1000 samples"
    runs: list[dict[str, float]] = []
    benchmark.pedantic(lambda: runs.append(run_cold(cache)), rounds=COLD_ROUNDS, iterations=1)
    best = min(runs, key=lambda run: run["first_result_s"])
    assert best["compile_s"] < COMPILED_S, f"the loop was compiled, not loaded from disk: {best}"
    benchmark.extra_info.update(best)
    record(
        cold_start_s=best,
        cold_start_target_s=COLD_START_TARGET_S,
        cold_start_meets_target=best["first_result_s"] <= COLD_START_TARGET_S,
    )
    show(
        capsys,
        f"cold start (best of {COLD_ROUNDS}, target {COLD_START_TARGET_S} s), seconds",
        [(key, f"{value:.3f}") for key, value in best.items()],
    )


def test_compile_time_cold_cache(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """System.compile_s of the representative diagram in a new process on an empty cache."""
    cold = run_cold(str(tmp_path))
    assert cold["compile_s"] > COMPILED_S, f"an empty cache should compile: {cold}"
    record(cold_compile_s=cold)
    show(
        capsys,
        "compile on an empty cache, seconds",
        [(key, f"{value:.3f}") for key, value in cold.items()],
    )


# --- python-control -------------------------------------------------------------------------------


def test_python_control_loop(
    benchmark: Any,
    design: RepresentativeDesign,
    system: System,
    timings: dict[str, Any],
    capsys: pytest.CaptureFixture[str],
) -> None:
    """The same closed loop in python-control's input_output_response (a shorter run)."""
    pytest.importorskip("control")
    loop = python_control_loop(design)
    benchmark.group = "python-control, 1e4 samples"
    responses = benchmark.pedantic(
        run_python_control, args=(design, loop, CONTROL_SAMPLES), rounds=2, iterations=1
    )
    engine = system.run(samples=CONTROL_SAMPLES, progress=False)
    for name in LOGGED:
        scale = np.max(np.abs(engine[name]))
        np.testing.assert_allclose(responses[name], engine[name], rtol=0, atol=1e-9 * scale)
    control_ns = per_sample(benchmark, CONTROL_SAMPLES)
    if control_ns is None:
        return
    record(python_control_ns_per_sample=control_ns, python_control_samples=CONTROL_SAMPLES)
    rows = [("python-control", f"{control_ns['min']:12.0f} ns per sample")]
    if timings.get("engine"):
        speedup = control_ns["min"] / timings["engine"]["min"]
        record(python_control_to_engine=speedup)
        rows.append(("engine speed-up", f"{speedup:12.0f} x"))
    show(capsys, "python-control, same closed loop", rows)


# --- the per-sample NaN/Inf check ----------------------------------------------------------------


def unchecked(system: System) -> System:
    """A copy of `system` whose loop checks the values at the end of each chunk only (what the
    engine did before it checked every sample), compiled."""
    logged = [(system.signals[name].start, system.signals[name].stop) for name in system.logged]
    source = generate_source(
        system.layout.block_layouts,
        system.calls,
        system.layout.n_signals,
        system.layout.x0.shape[0],
        logged,
        check_every_sample=False,
    )
    baseline = copy.copy(system)
    baseline.loop = load_loop(source, system.layout.block_layouts, python=False)[0]
    baseline.run(samples=1, progress=False)  # compile (or load) outside the timing
    return baseline


@pytest.mark.parametrize("loop", ["paper", "representative"])
def test_nonfinite_check_at_every_sample_costs_under_5_percent(
    loop: str, design: RepresentativeDesign, capsys: pytest.CaptureFixture[str]
) -> None:
    """The engine's loop (every signal and state checked at every sample) against the same
    loop checked at chunk ends only, in alternating rounds: ratio of the fastest loop times
    (run_s) under CHECK_TARGET, the medians recorded beside."""
    checked = paper_system() if loop == "paper" else build_system(design)
    baseline, samples = unchecked(checked), CHECK_SAMPLES[loop]
    loop_s: dict[str, list[float]] = {"checked": [], "chunk_end": []}
    for _ in range(CHECK_ROUNDS):
        for name, system in (("checked", checked), ("chunk_end", baseline)):
            run = system.run(samples=samples, progress=False)
            loop_s[name].append(run.metadata["timing"]["run_s"])
    ns = {
        name: {"min": min(times) / samples * 1e9, "median": np.median(times) / samples * 1e9}
        for name, times in loop_s.items()
    }
    ratio = {key: ns["checked"][key] / ns["chunk_end"][key] for key in ("min", "median")}
    record(
        **{
            f"nonfinite_check_{loop}": {
                "ns_per_sample": ns,
                "checked_to_chunk_end": ratio,
                "target": CHECK_TARGET,
                "samples": samples,
                "rounds": CHECK_ROUNDS,
            }
        }
    )
    show(
        capsys,
        f"{loop} loop, NaN/Inf check at every sample, ns per sample (fastest / median)",
        [(name, f"{timing['min']:7.1f} / {timing['median']:7.1f}") for name, timing in ns.items()]
        + [("ratio", f"{ratio['min']:7.3f} / {ratio['median']:7.3f}  (target {CHECK_TARGET})")],
    )
    assert ratio["min"] < CHECK_TARGET, ns
