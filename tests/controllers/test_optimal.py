"""The norm-optimal input (controllers.optimal), the ff_optimal block and the learning law,
held to their mathematics: the normal equations, the Riccati recursion's equality with them,
the exact model's rounding-level error, and the monotone decrease of norm-optimal learning on a
plant equal to its model."""

from __future__ import annotations

import dataclasses
import itertools
import warnings

import numpy as np
import pytest

from blocks import BuildError, Diagram
from blocks.linearize import LiftedMap
from controllers.optimal import (
    Weights,
    dense_optimal,
    difference_matrix,
    normal_matrix,
    optimal_input,
    riccati_optimal,
)
from ltvff.learning import Learner, learning_settings
from ltvff.scenario import load_scenario
from ltvff.settings import study_settings
from ltvff.study import resolve_study


@pytest.fixture(scope="module")
def paper_without_ff():
    """The paper loop without feedforward: its lifted map from the force to the error."""
    spec = load_scenario(None, ["blocks.ff.type=ff_none"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        system = spec.build()
    return system.lifted("ff.u", "err.y")


def random_ltv(samples: int, n: int, seed: int) -> LiftedMap:
    """A stable random LTV system with one input and one output."""
    rng = np.random.default_rng(seed)
    A = 0.9 * rng.standard_normal((samples, n, n)) / np.sqrt(n)
    A /= np.maximum(1.0, np.abs(np.linalg.eigvals(A)).max(axis=1) / 0.95)[:, None, None]
    return LiftedMap(
        times=np.arange(samples) * 1e-3,
        y0=rng.standard_normal((samples, 1)),
        A=A,
        B=rng.standard_normal((samples, n, 1)),
        C=rng.standard_normal((samples, 1, n)),
        D=rng.standard_normal((samples, 1, 1)) * 0.1,
        input="u",
        output="y",
        exact=True,
    )


def test_the_lifted_map_applies_as_its_dense_matrix() -> None:
    lifted = random_ltv(60, 3, seed=1)
    J = lifted.dense()
    u = np.random.default_rng(2).standard_normal(60)
    assert np.allclose(lifted.apply(u)[:, 0], J @ u, rtol=1e-12, atol=1e-12)
    assert np.allclose(lifted.apply_transpose(u)[:, 0], J.T @ u, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("weights", [Weights(1e-2, 0.0), Weights(1e-3, 1e-1), Weights(0.0, 1.0)])
def test_riccati_gives_the_minimiser_of_the_normal_equations(weights: Weights) -> None:
    lifted = random_ltv(150, 4, seed=3)
    J, e0 = lifted.dense(), lifted.y0[:, 0]
    u = riccati_optimal(lifted, weights)[:, 0]
    residual = normal_matrix(J, weights) @ u + J.T @ e0
    assert np.linalg.norm(residual) < 1e-10 * np.linalg.norm(J.T @ e0)
    assert np.allclose(u, dense_optimal(J, e0, weights), rtol=1e-9, atol=1e-12)


def test_the_difference_matrix_is_the_first_difference() -> None:
    u = np.array([1.0, 3.0, 2.0])
    assert np.array_equal(difference_matrix(3) @ u, [1.0, 2.0, -1.0])


def test_the_paper_loop_optimum_satisfies_its_normal_equations(paper_without_ff) -> None:
    weights = Weights(1e-20, 0.0)
    J, e0 = paper_without_ff.dense(), paper_without_ff.y0[:, 0]
    u = dense_optimal(J, e0, weights)
    gradient = normal_matrix(J, weights) @ u + J.T @ e0
    assert np.linalg.norm(gradient) < 1e-9 * np.linalg.norm(J.T @ e0)
    # the error left is at rounding level, and the Riccati recursion finds the same force
    assert np.abs(e0 + J @ u).max() < 1e-13
    riccati = optimal_input(paper_without_ff, weights, "riccati")
    assert np.abs(riccati - u).max() < 1e-4 * np.abs(u).max()


@pytest.fixture(scope="module")
def paper_optimal():
    spec = load_scenario(None, ["blocks.ff.type=ff_optimal"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        system = spec.build()
    return spec, system, system.run()


def test_ff_optimal_on_the_exact_model_drives_the_error_to_rounding(paper_optimal) -> None:
    spec, system, results = paper_optimal
    study = resolve_study(study_settings(spec), system)
    t, e = results.t, results.signals["err.y"]
    scan = (t >= study.scan[0]) & (t < study.scan[1])
    assert np.abs(e[scan]).max() < 1e-12
    # its peak force is the rigid body's m max|a_d| (the beam's mass times the setpoint's a_max)
    setpoint, plant = spec.data["blocks"]["setpoint"], system.blocks["plant"]
    rigid_peak = plant.rho * plant.A * plant.L * setpoint["a_max"]
    assert abs(np.abs(results.signals["ff.u"]).max() - rigid_peak) < 0.01 * rigid_peak


def test_ff_optimal_is_zero_after_the_run_it_was_computed_for(paper_optimal) -> None:
    _, system, results = paper_optimal
    sim = system.simulator()
    sim.advance(results.samples + 5)
    assert sim.signal("ff.u")[0] == 0.0


def ff_optimal_diagram(**ff: object) -> Diagram:
    d = Diagram("optimal_errors")
    d.add("setpoint", "setpoint", distance=0.03, v_max=0.125, a_max=5.0, j_max=500.0,
          s_max=1e5, t0=0.01)  # fmt: skip
    d.add("poi", "poi_cosine")
    d.add("ff", "ff_optimal", **ff)
    d.add("plant", "modal_beam")
    d.connect("setpoint.ref", "ff.ref")
    d.connect("poi.poi", "ff.poi")
    d.connect("poi.r_p", "plant.r_p")
    d.connect("ff.u", "plant.force")
    return d


@pytest.mark.parametrize(
    ("ff", "t_end", "key"),
    [
        ({}, None, "sim.t_end"),
        ({"plant": "beam"}, 0.05, "ff.plant"),
        ({"error": "err.y"}, 0.05, "ff.error"),
        ({"input_weight": 0.0}, 0.05, "ff.input_weight"),
        ({"rate": 2}, 0.05, "ff.rate"),
        ({"plant": "poi"}, 0.05, "ff.plant"),  # no beam: its model cannot take its place
    ],
)
def test_ff_optimal_refuses_what_it_cannot_compute(ff: dict, t_end: float | None, key: str) -> None:
    with pytest.raises(BuildError) as caught:
        ff_optimal_diagram(**ff).build(Ts=1e-4, t_end=t_end)
    assert caught.value.key == key


def test_norm_optimal_learning_is_monotone_on_an_exact_model() -> None:
    """||e_{j+1}||^2 + w ||du||^2 <= ||e_j||^2: du = 0 is a candidate of each trial's problem,
    and with the model equal to the plant e_{j+1} = e_j + J du exactly (the paper's plant is the
    default learning model: a 5-mode modal beam of Table I)."""
    spec = load_scenario(None, ["blocks.ff.type=ff_acceleration"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        system = spec.build()
    study = resolve_study(study_settings(spec), system)
    settings = learning_settings(spec, study.feedforward)
    unfiltered = dataclasses.replace(settings, step_weight=1e-20, robustness_hz=None)
    learner = Learner(system, study, unfiltered)
    trials = list(learner.trials(3))
    for before, after in itertools.pairwise(trials):
        step = after.force - before.force
        decrease = before.error @ before.error - after.error @ after.error
        assert decrease >= 1e-20 * (step @ step) * (1 - 1e-6)
    assert trials[-1].metrics["scan_max_abs_e"] < 0.01 * trials[0].metrics["scan_max_abs_e"]


def test_ff_optimal_follows_a_change_of_the_loop_it_was_computed_for(paper_optimal) -> None:
    """Its force depends on every block of the loop: a new feedback crossover (a sweep's
    with_values, a simulator's set_param) recomputes it, as a fresh build does."""
    spec, system, results = paper_optimal
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fresh = spec.with_overrides(["blocks.fb.crossover_hz=80"]).build()
        changed = system.with_values({"fb.crossover_hz": 80.0})
    expected = fresh.run().signals["ff.u"]
    assert not np.allclose(expected, results.signals["ff.u"], rtol=1e-3, atol=0)
    assert np.array_equal(changed.run().signals["ff.u"], expected)
    sim = system.simulator()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim.set_param("fb.crossover_hz", 80.0)
    sim.advance(results.samples)
    assert np.array_equal(sim.results().signals["ff.u"], expected)
