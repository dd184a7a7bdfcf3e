"""Per-sample cost of the beam plant blocks in a diagram, against hand-written njit loops.

    force (sine) -> plant.force,  POI (sine: 0.1 (1 - cos(12.5 pi t))) -> plant.r_p,  log plant.y

Each hand loop computes the same sources and every plant output (y, y_sensors, y_rb, shape)
with the same arrays and the same njit arithmetic (plants.beam_kernels), in one fused loop
without the engine. Timings are the fastest of the rounds of Simulator.advance (per-run set-up
excluded); both go to benchmarks/results/plant_speed.json with their ratio (target 1.3).

    pytest benchmarks/test_plant_speed.py      # ~1.5 minutes (~1 once the 13 loops are cached)
"""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numba
import numpy as np
import pytest

from blocks import Block, Diagram, Simulator
from blocks.files import write_text_atomic
from blocks.system import versions
from plants.beam_kernels import (
    bank_step,
    cn_substeps,
    columns_dot,
    modal_compliance_dot,
    modal_hermite_dot,
    nodal_hermite,
    on_beam,
    rigid_step,
    rows_dot,
    windows_dot,
)
from plants.fd_blocks import FiniteDifferenceBeam
from plants.modes_blocks import ModalBeam

TS = 1e-4
ROUNDS = 3
RATIO_TARGET = 1.3
DISPLAY_POINTS = 2  # the minimum: shape costs O(display_points N) per sample (exact FD, modal)
FORCE = (1.0, 50.0)  # amplitude [N], frequency [Hz] of the force sine
POI = (0.1, 6.25, -np.pi / 2, 0.1)  # amplitude, Hz, phase, bias: 0.1 (1 - cos(12.5 pi t))
RESULTS = Path(__file__).with_name("results") / "plant_speed.json"
CASES = [
    ("modal", 5, 100_000),
    ("modal", 20, 50_000),
    ("modal", 100, 20_000),
    *[("exact", n, 40_000 if n <= 200 else 20_000) for n in (50, 100, 200, 400, 800)],
    *[("implicit", n, 20_000 if n <= 200 else 5_000) for n in (50, 100, 200, 400, 800)],
]


def plant_block(kind: str, n: int) -> Block:
    """The plant of one case (default sensors, DISPLAY_POINTS display points)."""
    if kind == "modal":
        return ModalBeam(n_modes=n, display_points=DISPLAY_POINTS)
    return FiniteDifferenceBeam(n_intervals=n, integrator=kind, display_points=DISPLAY_POINTS)


def diagram(plant: Block) -> Diagram:
    """Force and POI sources driving the plant; y is logged."""
    d = Diagram("plant_speed")
    d.add("force", "sine", amplitude=FORCE[0], frequency_hz=FORCE[1])
    d.add("poi", "sine", amplitude=POI[0], frequency_hz=POI[1], phase=POI[2], bias=POI[3])
    d.add("plant", plant)
    d.connect("force.y", "plant.force")
    d.connect("poi.y", "plant.r_p")
    return d


# --- the hand-written loops ---------------------------------------------------------------------


@numba.njit
def sources(t: float) -> tuple[float, float]:
    """The force and r_p of the sine blocks at time t."""
    u = FORCE[0] * np.sin(2.0 * np.pi * FORCE[1] * t)
    r = POI[3] + POI[0] * np.sin(2.0 * np.pi * POI[1] * t + POI[2])
    return u, r


@numba.njit
def modal_loop(
    n: int,
    x: np.ndarray,
    sensors: np.ndarray,
    shape: np.ndarray,
    log: np.ndarray,
    p: tuple[np.ndarray, ...],
) -> None:
    """The modal plant: y at r_p from the analytic shapes, fixed rows, exact ZOH update."""
    rigid_phi, rigid_gamma, phi, gamma, length, beta, hyperbolic, trigonometric = p[:8]
    one, s_rows, d_columns = p[8:]
    for k in range(n):
        u, r_p = sources(k * TS)
        r = on_beam(r_p, length[0])
        flexible = modal_compliance_dot(r, length[0], beta, hyperbolic, trigonometric, one[0], x, 2)
        log[k] = x[0] + flexible
        rows_dot(s_rows, x, 2, x[0], sensors)
        columns_dot(d_columns, x, 2, 0.0, shape)
        bank_step(x, rigid_phi, rigid_gamma, phi, gamma, u)


@numba.njit
def exact_loop(
    n: int,
    x: np.ndarray,
    sensors: np.ndarray,
    shape: np.ndarray,
    log: np.ndarray,
    p: tuple[np.ndarray, ...],
) -> None:
    """The exact FD plant: y at r_p by Hermite on modal rows, fixed rows, exact ZOH update."""
    rigid_phi, rigid_gamma, phi, gamma, nodes, grid, values, slopes, s_rows, d_columns = p
    for k in range(n):
        u, r_p = sources(k * TS)
        r = on_beam(r_p, grid[1])
        log[k] = x[0] + modal_hermite_dot(r, nodes, grid[0], values, slopes, x, 2)
        rows_dot(s_rows, x, 2, x[0], sensors)
        columns_dot(d_columns, x, 2, 0.0, shape)
        bank_step(x, rigid_phi, rigid_gamma, phi, gamma, u)


@numba.njit
def implicit_loop(
    n: int,
    x: np.ndarray,
    sensors: np.ndarray,
    shape: np.ndarray,
    log: np.ndarray,
    p: tuple[np.ndarray, ...],
) -> None:
    """The implicit FD plant: nodal Hermite y, window rows, CN substeps and the rigid ZOH."""
    rigid_phi, rigid_gamma, nodes, grid, stiffness, substitution, load, mass = p[:8]
    step, substeps, lagged, dv, slope_starts, slope_weights = p[8:14]
    s_starts, s_weights, d_starts, d_weights = p[14:]
    for k in range(n):
        u, r_p = sources(k * TS)
        r = on_beam(r_p, grid[1])
        log[k] = x[0] + nodal_hermite(r, nodes, grid[0], slope_starts, slope_weights, x, 2)
        windows_dot(s_starts, s_weights, x, 2, x[0], sensors)
        windows_dot(d_starts, d_weights, x, 2, 0.0, shape)
        h, lag = step[0], step[1]
        cn_substeps(x, stiffness, substitution, load, h, lag, substeps[0], u, mass, lagged, dv)
        rigid_step(x, rigid_phi, rigid_gamma, u)


LOOPS = {"modal": modal_loop, "exact": exact_loop, "implicit": implicit_loop}
BANK = ("rigid_phi", "rigid_gamma", "phi", "gamma")
ARRAYS = {  # the kernel arrays each loop unpacks, in its order
    "modal": (
        *BANK,
        "length",
        "beta",
        "hyperbolic",
        "trigonometric",
        "one_exponential",
        "sensor_rows",
        "display_columns",
    ),
    "exact": (*BANK, "nodes", "grid", "values", "slopes", "sensor_rows", "display_columns"),
    "implicit": (
        *("rigid_phi", "rigid_gamma", "nodes", "grid", "stiffness", "substitution"),
        *("load", "mass", "step", "substeps", "lagged", "dv", "slope_starts", "slope_weights"),
        *("sensor_starts", "sensor_weights", "display_starts", "display_weights"),
    ),
}


def hand_runner(plant: Block, kind: str, samples: int) -> tuple[Callable[[], None], np.ndarray]:
    """A zero-argument run of the hand loop (fresh state each call) and its log of y."""
    kernel_arrays = plant.kernel_params(TS)
    assert set(kernel_arrays) == set(ARRAYS[kind]), "the hand loop must use every kernel array"
    arrays = tuple(kernel_arrays[name] for name in ARRAYS[kind])
    widths = plant.output_widths()
    sensors, shape = np.zeros(widths["y_sensors"]), np.zeros(widths["shape"])
    log = np.zeros(samples)
    loop = LOOPS[kind]

    def run() -> None:
        loop(samples, np.zeros(plant.n_states()), sensors, shape, log, arrays)

    return run, log


# --- timing and recording ---------------------------------------------------------------------


def fastest(run: Callable[[], Any], setup: Callable[[], Any] = lambda: None) -> float:
    """Fastest of ROUNDS timed calls after one warm-up [s]; setup runs untimed before each."""
    best = np.inf
    for round_ in range(ROUNDS + 1):
        setup()
        started = time.perf_counter()
        run()
        elapsed = time.perf_counter() - started
        if round_:
            best = min(best, elapsed)
    return best


def write_results(rows: list[dict[str, Any]]) -> None:
    """The table as results/plant_speed.json, written atomically (temp file, rename)."""
    data = {
        "rows": rows,
        "ratio_target": RATIO_TARGET,
        "config": {
            "Ts": TS,
            "rounds": ROUNDS,
            "display_points": DISPLAY_POINTS,
            "sensors": ModalBeam().sensors.tolist(),
            "substeps": FiniteDifferenceBeam().substeps,
        },
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), **versions()},
        "updated": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    write_text_atomic(RESULTS, json.dumps(data, indent=2) + "\n")


@pytest.fixture(scope="module")
def table(request: pytest.FixtureRequest) -> Iterator[list[dict[str, Any]]]:
    """Rows collected by the cases; written, and printed past the capture, at the end."""
    rows: list[dict[str, Any]] = []
    yield rows
    if not rows:
        return
    write_results(rows)
    capture = request.config.pluginmanager.getplugin("capturemanager")
    with capture.global_and_fixture_disabled():
        print("\nplant       N   block ns/sample   hand ns/sample   ratio")
        for row in rows:
            print(
                f"{row['plant']:<9}{row['n']:>4}{row['block_ns']:>15.0f}"
                f"{row['hand_ns']:>17.0f}{row['ratio']:>10.2f}"
            )


@pytest.mark.parametrize(("kind", "n", "samples"), CASES, ids=[f"{k}-{n}" for k, n, _ in CASES])
def test_plant_per_sample_cost(
    benchmark: Any, table: list[dict[str, Any]], kind: str, n: int, samples: int
) -> None:
    """One plant in its diagram against its hand loop: same y, then ns per sample of each."""
    plant = plant_block(kind, n)
    system = diagram(plant).build(TS, log=["plant.y"])
    hand, hand_log = hand_runner(plant, kind, samples)
    hand()
    engine = system.run(samples=samples, progress=False)["plant.y"]
    scale = np.abs(hand_log).max()
    np.testing.assert_allclose(engine, hand_log, rtol=0, atol=1e-12 * scale)

    simulators: list[Simulator] = []

    def fresh() -> tuple[tuple[Simulator], dict[str, Any]]:
        simulators.append(system.simulator())
        return (simulators[-1],), {}

    benchmark.group = f"{kind} plant"
    benchmark.pedantic(
        lambda sim: sim.advance(samples), setup=fresh, rounds=ROUNDS, warmup_rounds=1
    )
    if benchmark.stats is None:
        return  # benchmarks disabled: the equality check above still ran
    block_s = benchmark.stats.stats.min
    hand_s = fastest(hand)
    row = {
        "plant": kind,
        "n": n,
        "samples": samples,
        "block_ns": block_s / samples * 1e9,
        "hand_ns": hand_s / samples * 1e9,
        "ratio": block_s / hand_s,
    }
    benchmark.extra_info.update(row)
    table.append(row)
