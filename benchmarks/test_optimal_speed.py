"""The optimal feedforward's costs, as ratios to a run of the same loop in the same process: the
lifted map J of the paper loop (3400 samples: the probe along the run, then the dense K x K
matrix), the normal-equation solve and the Riccati recursion on it; and on a run of 1e5
samples (the paper scenario for 10 s), where the dense matrix would take 80 GB, the probe and
the Riccati recursion alone.

    python -m pytest benchmarks/test_optimal_speed.py -q -s   # ~2 min; results/optimal_speed.json

Each figure is the fastest of ROUNDS (the least disturbed by other load).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from blocks import System
from blocks.linearize import LiftedMap
from controllers.optimal import Weights, dense_optimal, riccati_optimal
from ltvff.metrics import write_json
from ltvff.scenario import load_scenario

RESULTS = "benchmarks/results/optimal_speed.json"
ROUNDS = 3
WEIGHTS = Weights(1e-20, 0.0)  # ff_optimal's defaults
FOUND: dict[str, Any] = {}


def fastest(action: Callable[[], Any], rounds: int = ROUNDS) -> tuple[float, Any]:
    """The least wall seconds of `rounds` calls of `action`, and its last result."""
    best, result = float("inf"), None
    for _ in range(rounds):
        started = time.perf_counter()
        result = action()
        best = min(best, time.perf_counter() - started)
    return best, result


def paper_loop(t_end: float) -> System:
    spec = load_scenario(None, ["blocks.ff.type=ff_none", f"sim.t_end={t_end}"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return spec.build()


def costs(system: System, dense: bool) -> dict[str, float]:
    """Seconds of a run, of the lifted map, and of the solves (the dense ones when `dense`)."""
    run_s, _ = fastest(lambda: system.run(progress=False))
    lifted_s, lifted = fastest(lambda: system.lifted("ff.u", "err.y"))
    assert isinstance(lifted, LiftedMap)
    found = {"samples": lifted.samples, "run_s": run_s, "lifted_s": lifted_s}
    riccati_s, u = fastest(lambda: riccati_optimal(lifted, WEIGHTS), 1 if not dense else ROUNDS)
    found["riccati_s"] = riccati_s
    if dense:
        found["dense_J_s"], J = fastest(lifted.dense)
        found["dense_solve_s"], u_dense = fastest(
            lambda: dense_optimal(J, lifted.y0[:, 0], WEIGHTS)
        )
        found["riccati_vs_dense"] = float(np.abs(u[:, 0] - u_dense).max() / np.abs(u_dense).max())
    return found


@pytest.mark.parametrize(("name", "t_end", "dense"), [("paper", 0.34, True), ("1e5", 10.0, False)])
def test_optimal_costs(name: str, t_end: float, dense: bool) -> None:
    found = costs(paper_loop(t_end), dense)
    found["ratio_lifted_to_run"] = found["lifted_s"] / found["run_s"]
    found["ratio_riccati_to_run"] = found["riccati_s"] / found["run_s"]
    FOUND[name] = found
    print(f"\n{name}: " + ", ".join(f"{k} {v:.4g}" for k, v in found.items()))
    write_json(RESULTS, FOUND)
