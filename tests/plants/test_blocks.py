"""The modal_beam and fd_beam blocks in diagrams, against scipy, plants.fd and each other.

Each plant is driven by two array sources (force and r_p, one row per sample) so one compiled
system per plant serves every run: the histories change through Simulator.set_param.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.signal import cont2discrete, dlsim

from blocks import BuildError, Diagram, Results, SimulationError, Simulator, System, parse_spec
from blocks.codegen import skipped_outputs
from blocks.flatten import flatten
from blocks.schedule import output_calls
from plants import fd
from plants.fd_blocks import FiniteDifferenceBeam
from plants.lti import modal_state_space
from plants.modes_blocks import ModalBeam
from plants.parameters import BeamParameters

PARAMS = BeamParameters()
TS = 1e-4
SAMPLES = 800  # 80 ms: a pulse response decays, the POI travels 0 -> 0.2 m
SENSORS = (0.0, 0.1, 0.3, 0.6)  # the fixed positions of the comparison
N_MODES, N_INTERVALS = 20, 100
TIME = np.arange(SAMPLES) * TS
PULSE = np.where(TIME < 1e-3, 1.0, 0.0)  # 1 N for 1 ms
ACCELERATION = np.where(TIME < 0.02, 5.0 * np.sin(np.pi * TIME / 0.02) ** 2, 0.0)
SMOOTH = PARAMS.mass * ACCELERATION  # a smooth 5 m/s^2 acceleration bump
MOVING = 0.1 * (1.0 - np.cos(12.5 * np.pi * TIME))  # the paper's POI, eq. (23)
FORCES = {"pulse": PULSE, "smooth": SMOOTH}
PLANTS = ("modal", "exact", "implicit")


def diagram(plant: ModalBeam | FiniteDifferenceBeam) -> Diagram:
    """force and poi array sources driving the plant."""
    d = Diagram("beam")
    d.add("force", "table", values=PULSE)
    d.add("poi", "table", values=MOVING)
    d.add("plant", plant)
    d.connect("force.y", "plant.force")
    d.connect("poi.y", "plant.r_p")
    return d


@pytest.fixture(scope="module")
def systems() -> dict[str, System]:
    """The 20-mode modal plant and the FD plant (N = 100) with both integrators, compiled once."""
    plants = {
        "modal": ModalBeam(n_modes=N_MODES, sensors=SENSORS),
        "exact": FiniteDifferenceBeam(n_intervals=N_INTERVALS, sensors=SENSORS),
        "implicit": FiniteDifferenceBeam(
            n_intervals=N_INTERVALS, sensors=SENSORS, integrator="implicit"
        ),
    }
    return {name: diagram(plant).build(TS) for name, plant in plants.items()}


def simulate(system: System, force: np.ndarray, poi: np.ndarray, **changes: object) -> Simulator:
    """SAMPLES samples of the system under these force and r_p histories (plant changes too)."""
    sim = system.simulator()
    sim.set_param("force.values", force)
    sim.set_param("poi.values", poi)
    for name, value in changes.items():
        sim.set_param(f"plant.{name}", value)
    sim.advance(SAMPLES)
    return sim


def run(system: System, force: np.ndarray, poi: np.ndarray, **changes: object) -> Results:
    """The results of simulate()."""
    return simulate(system, force, poi, **changes).results()


def deflections(results: Results) -> np.ndarray:
    """Columns y(r) - y_rb at the sensors, then at the POI."""
    rigid = results["plant.y_rb"]
    return np.column_stack(
        [results["plant.y_sensors"] - rigid[:, None], results["plant.y"] - rigid]
    )


def relative_errors(got: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Max |got - reference| per column over the max |reference| of that column."""
    return np.abs(got - reference).max(axis=0) / np.abs(reference).max(axis=0)


@pytest.mark.parametrize("plant", PLANTS)
def test_outputs_nobody_reads_are_not_computed_and_change_nothing(
    systems: dict[str, System], plant: str
) -> None:
    """Logging y alone, the sensors, rigid body and shape are skipped (optional outputs) and y
    is the same to the last bit."""
    full = systems[plant]
    alone = diagram(full.layout.flat.blocks["plant"]).build(TS, log=["plant.y"])
    y = alone.signals["plant.y"]
    skipped = skipped_outputs(alone.layout.block_layouts, [(y.start, y.stop)])
    assert skipped == {"plant.y_sensors", "plant.y_rb", "plant.shape"}
    np.testing.assert_array_equal(
        run(alone, SMOOTH, MOVING)["plant.y"], run(full, SMOOTH, MOVING)["plant.y"]
    )


def test_ports_feedthrough_and_states() -> None:
    """Same ports on both plants; y feeds through from r_p only, the rest from the state."""
    widths = {"y": 1, "y_sensors": 4, "y_rb": 1, "shape": 7}
    feedthrough = {"y": ("r_p",), "y_sensors": (), "y_rb": (), "shape": ()}
    for plant, states in [
        (ModalBeam(n_modes=3, sensors=SENSORS, display_points=7), 8),
        (FiniteDifferenceBeam(n_intervals=10, sensors=SENSORS, display_points=7), 22),
        (
            FiniteDifferenceBeam(
                n_intervals=10, sensors=SENSORS, display_points=7, integrator="implicit"
            ),
            24,
        ),
    ]:
        assert plant.input_widths() == {"force": 1, "r_p": 1}
        assert plant.output_widths() == widths
        assert plant.direct_feedthrough() == feedthrough
        assert plant.n_states() == states


def test_loops_close_through_the_force_but_not_through_r_p() -> None:
    """plant.y -> gain -> plant.force is a loop with delay; into plant.r_p it is algebraic."""
    for port in ("force", "r_p"):
        d = Diagram("loop")
        d.add("plant", ModalBeam(n_modes=2))
        d.add("fb", "gain")
        d.add("other", "constant", value=0.1)
        d.connect("plant.y", "fb.u")
        d.connect("fb.y", f"plant.{port}")
        d.connect("other.y", "plant.r_p" if port == "force" else "plant.force")
        if port == "force":
            assert output_calls(flatten(d)).count("plant") == 1
        else:
            with pytest.raises(BuildError, match="algebraic loop"):
                d.build(TS)


def test_one_sample_zoh_matches_solve_ivp(systems: dict[str, System]) -> None:
    """Two samples of the modal block equal the ODE integrated over each held-force interval
    (rigid body and modes 1-5, where an explicit integrator is cheap; dlsim checks all 20)."""
    kept = 5
    ss = modal_state_space(PARAMS, kept, 0.0)  # states [y_rb, y_rb', eta_1, eta_1', ...]
    modes = np.arange(kept)
    order = np.concatenate([[0, 1], np.column_stack([2 + modes, 2 + N_MODES + modes]).ravel()])
    sim = systems["modal"].simulator()
    sim.set_param("force.values", np.concatenate([[0.7, -0.3], np.zeros(SAMPLES - 2)]))
    x = np.zeros(order.size)
    for u in (0.7, -0.3):
        sim.advance(1)
        solution = solve_ivp(
            lambda _, z, u=u: ss.A @ z + ss.B[:, 0] * u,
            (0.0, TS),
            x,
            method="DOP853",
            rtol=1e-12,
            atol=1e-14 * max(np.abs(x).max(), 1e-9),
        )
        block = sim.state("plant")[order]
        np.testing.assert_allclose(block, solution.y[:, -1], rtol=1e-9)
        x = block


def test_modal_block_matches_dlsim_of_the_frozen_lti_model(systems: dict[str, System]) -> None:
    """At fixed r_p, y, y_sensors and shape equal scipy's ZOH + dlsim of plants.lti's model."""
    r_p = 0.13
    display = ModalBeam().display_positions()
    ss = modal_state_space(PARAMS, N_MODES, r_p, sensors=[*SENSORS, *display])
    force = PULSE + SMOOTH
    discrete = cont2discrete((ss.A, ss.B, ss.C, ss.D), TS, method="zoh")
    _, y_lti, x_lti = dlsim((*discrete[:4], TS), force)
    flexible_lti = y_lti - x_lti[:, :1]
    results = run(systems["modal"], force, np.full(SAMPLES, r_p))
    rigid = results["plant.y_rb"]
    np.testing.assert_allclose(rigid, x_lti[:, 0], rtol=1e-10)  # scipy: one expm of 42 states
    got = np.column_stack([deflections(results)[:, [-1, 0, 1, 2, 3]], results["plant.shape"]])
    assert np.all(relative_errors(got, flexible_lti) < 1e-9)


@pytest.mark.parametrize("plant", PLANTS)
def test_rigid_body_is_the_double_integral_of_force_over_mass(
    systems: dict[str, System], plant: str
) -> None:
    """y_rb(t_k) = (1/m) int int u for the held force, exactly; the deflection has no momentum."""
    force = PULSE - 0.5 * SMOOTH
    sim = simulate(systems[plant], force, MOVING)
    k, j = np.arange(SAMPLES)[:, None], np.arange(SAMPLES)[None, :]
    exact = ((j < k) * (k - j - 0.5) * force[None, :]).sum(axis=1) * TS**2 / PARAMS.mass
    np.testing.assert_allclose(sim.results()["plant.y_rb"], exact, rtol=1e-12, atol=1e-20)
    if plant == "implicit":  # nodal deflection and rate: zero mass-weighted mean
        mass, x = fd.fd_beam_matrices(PARAMS, N_INTERVALS).mass, sim.state("plant")
        for part in (x[2 : 3 + N_INTERVALS], x[3 + N_INTERVALS :]):
            assert abs(mass @ part) <= 1e-14 * mass.sum() * np.abs(part).max()


@pytest.mark.parametrize("plant", PLANTS)
def test_y_at_a_fixed_poi_equals_the_sensor_there(systems: dict[str, System], plant: str) -> None:
    """The run-time r_p map agrees with the precomputed sensor rows; shape ends match sensors."""
    for column, r_p in enumerate(SENSORS):
        flexible = deflections(run(systems[plant], SMOOTH, np.full(SAMPLES, r_p)))
        scale = np.abs(flexible[:, column]).max()
        np.testing.assert_allclose(flexible[:, -1], flexible[:, column], rtol=0, atol=1e-12 * scale)
    results = run(systems[plant], SMOOTH, MOVING)
    flexible = deflections(results)
    scale = np.abs(flexible).max()  # y - y_rb rounds at the rigid motion's last digit
    np.testing.assert_allclose(
        results["plant.shape"][:, [0, -1]], flexible[:, [0, 3]], atol=1e-9 * scale
    )


def test_fd_exact_block_reproduces_the_modal_zoh_of_plants_fd(systems: dict[str, System]) -> None:
    """The exact FD block equals fd_modal_zoh stepped in NumPy, read by hermite_output_row."""
    zoh = fd.fd_modal_zoh(PARAMS, N_INTERVALS, TS)
    eta, expected = np.zeros((N_INTERVALS, 2)), np.zeros(SAMPLES)
    for k in range(SAMPLES):
        row = fd.hermite_output_row(zoh.modes.r, MOVING[k])[0]
        expected[k] = row @ (zoh.modes.shapes @ eta[:, 0])
        eta = np.einsum("nij,nj->ni", zoh.Phi, eta) + zoh.Gamma * PULSE[k]
    got = deflections(run(systems["exact"], PULSE, MOVING))[:, -1]
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-10 * np.abs(expected).max())


def test_fd_implicit_block_reproduces_fd_cn_step(systems: dict[str, System]) -> None:
    """The implicit FD block equals plants.fd.fd_cn_step, read by hermite_output_row."""
    stepper = fd.fd_cn_stepper(PARAMS, N_INTERVALS, TS, substeps=8)
    rigid, q, v = np.zeros(2), np.zeros(N_INTERVALS + 1), np.zeros(N_INTERVALS + 1)
    expected = np.zeros(SAMPLES)
    for k in range(SAMPLES):
        expected[k] = fd.hermite_output_row(stepper.r, MOVING[k])[0] @ q
        rigid, q, v = fd.fd_cn_step(stepper, rigid, q, v, PULSE[k])
    got = deflections(run(systems["implicit"], PULSE, MOVING))[:, -1]
    # two substitution orders (LAPACK's, the kernel's), each rounding ~1e-14 per solve
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9 * np.abs(expected).max())


@pytest.mark.parametrize("force", FORCES)
def test_fd_exact_matches_the_20_mode_modal_plant(systems: dict[str, System], force: str) -> None:
    """At r = 0, 0.1, 0.3, 0.6 and at the moving POI, within 3e-3 of the deflection (N = 100)."""
    modal = deflections(run(systems["modal"], FORCES[force], MOVING))
    exact = deflections(run(systems["exact"], FORCES[force], MOVING))
    errors = relative_errors(exact, modal)
    assert np.all(errors < 3e-3), errors


def test_implicit_converges_to_exact_at_second_order(systems: dict[str, System]) -> None:
    """Pulse response error of CN against the exact ZOH falls ~4x per doubling of substeps."""
    exact = deflections(run(systems["exact"], PULSE, MOVING))
    errors = np.array(
        [
            relative_errors(deflections(run(systems["implicit"], PULSE, MOVING, substeps=s)), exact)
            for s in (8, 16, 32)
        ]
    ).max(axis=1)
    orders = np.log2(errors[:-1] / errors[1:])
    assert errors[-1] < 2e-3
    np.testing.assert_allclose(orders, 2.0, atol=0.2)


def test_implicit_deflection_does_not_drift(systems: dict[str, System]) -> None:
    """With 64 substeps CN is within 2e-6 of exact on the smooth profile: the momentum rounding
    leaks (~1e-16 a substep) are removed, not integrated into a drift (6.7e-6 here without)."""
    exact = deflections(run(systems["exact"], SMOOTH, MOVING))
    implicit = deflections(run(systems["implicit"], SMOOTH, MOVING, substeps=64))
    assert relative_errors(implicit, exact).max() < 2e-6


def test_too_few_substeps_warn_at_build() -> None:
    """One CN substep per sample at Ts = 1e-4 s is 4% off on omega_1: warn, naming the fix."""
    plant = FiniteDifferenceBeam(n_intervals=20, integrator="implicit", substeps=1)
    with pytest.warns(UserWarning, match="use substeps >= 7"):
        plant.kernel_params(TS)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plant.with_values(substeps=7).kernel_params(TS)


@pytest.mark.parametrize(
    ("block", "values", "key", "match"),
    [
        (ModalBeam, {"n_modes": 0}, "n_modes", ">= 1"),
        (ModalBeam, {"sensors": [0.0, 0.7]}, "sensors", r"on the beam \[0, 0.6\]"),
        (ModalBeam, {"sensors": []}, "sensors", "must not be empty"),
        (ModalBeam, {"L": 0.5}, "sensors", r"\[0, 0.5\]"),
        (ModalBeam, {"E": 0.0}, "E", "> 0"),
        (ModalBeam, {"damping": "viscous"}, "damping", "must be one of"),
        (ModalBeam, {"damping": "ratios", "damping_ratios": []}, "damping_ratios", "not be empty"),
        (ModalBeam, {"display_points": 1}, "display_points", ">= 2"),
        (FiniteDifferenceBeam, {"n_intervals": 3}, "n_intervals", ">= 4"),
        (FiniteDifferenceBeam, {"substeps": 0}, "substeps", ">= 1"),
        (FiniteDifferenceBeam, {"integrator": "rk4"}, "integrator", "must be one of"),
        (FiniteDifferenceBeam, {"max_frequency_error": 0.0}, "max_frequency_error", "> 0"),
        (
            FiniteDifferenceBeam,
            {"integrator": "implicit", "damping": "ratios"},
            "damping",
            "Kelvin-Voigt",
        ),
    ],
)
def test_bad_parameters_name_themselves(
    block: type, values: dict[str, object], key: str, match: str
) -> None:
    """Each invalid value is a BuildError keyed by the parameter, saying what is allowed."""
    with pytest.raises(BuildError, match=match) as info:
        block(**values)
    assert info.value.key == key


@pytest.mark.parametrize("plant", PLANTS)
def test_poi_off_the_beam_stops_the_run_naming_the_port(
    systems: dict[str, System], plant: str
) -> None:
    """r_p = 0.7 m on a 0.6 m beam makes y non-finite: a SimulationError at that sample."""
    poi = MOVING.copy()
    poi[100] = 0.7
    with pytest.raises(SimulationError, match="sample 100") as info:
        run(systems[plant], PULSE, poi)
    assert info.value.key == "plant.y"


def test_damping_ratios_repeat_their_last_value() -> None:
    """damping = 'ratios' gives mode i ratio i, the last one for the modes beyond the list."""
    plant = ModalBeam(n_modes=4, damping="ratios", damping_ratios=[0.15, 0.05])
    np.testing.assert_array_equal(plant.modes().zeta, [0.15, 0.05, 0.05, 0.05])
    assert ModalBeam().modes().zeta[0] == pytest.approx(0.010, rel=0.01)  # Kelvin-Voigt
    fd_plant = FiniteDifferenceBeam(n_intervals=6, damping="ratios", damping_ratios=[0.2])
    assert fd_plant.beam_parameters(6).damping == (0.2,) * 6


def test_spec_files_name_the_plants_and_read_back() -> None:
    """A diagram with both plants writes to a spec and reads back to the same parameters."""
    d = Diagram("specs")
    d.add("force", "constant", value=1.0)
    d.add("poi", "constant", value=0.1)
    d.add("modal", ModalBeam(n_modes=7, sensors=[0.2]))
    d.add("fd", FiniteDifferenceBeam(integrator="implicit", substeps=12, c_d=0.3))
    for plant in ("modal", "fd"):
        d.connect("force.y", f"{plant}.force")
        d.connect("poi.y", f"{plant}.r_p")
    text = d.to_spec(TS).to_toml()
    assert 'type = "modal_beam"' in text and 'type = "fd_beam"' in text
    again = parse_spec(text).diagram()
    for name in ("modal", "fd"):
        assert again.elements[name].spec_values() == d.elements[name].spec_values()
