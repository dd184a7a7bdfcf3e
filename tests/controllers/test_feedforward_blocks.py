"""Feedforward blocks in diagrams: the laws they wrap, ZOH advance, inverses, build-time checks.

Independent references: the closed-form C(r) of docs/model.md section 3 (eq. 22), the POI formula,
the planner's evaluate(), and for the inverses the model each one inverts, driven by the block's
force held over every sample (ZOH) and propagated exactly by matrix exponentials, read mid-sample.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from scipy.integrate import quad
from scipy.linalg import expm
from scipy.optimize import brentq

from blocks import BuildError, Diagram, Results, SimulationError, System
from controllers.feedforward_blocks import AccelerationFeedforward, SnapLTIFeedforward
from controllers.ltv import COMPLIANCE_INVERSE, RESONANT
from controllers.ltv_blocks import (
    ComplianceInverseFeedforward,
    ResonantFeedforward,
    SnapLTVFeedforward,
)
from controllers.poi_blocks import PoiCosine, PoiFunction
from controllers.setpoint import plan_snap_profile
from controllers.setpoint_blocks import Setpoint
from plants.modes import beam_modes
from plants.parameters import BeamParameters

from .helpers import COSINE_LTV, make_ltv_inverse

TS = 1e-4
T_END = 0.1  # rest, the whole acceleration (0.01 to 0.05 s) and half of the scan
BEAM = BeamParameters()
M = BEAM.mass
OMEGA_1 = float(beam_modes(BEAM, 1).omega[0])
ZETA_S = 0.15
R0, W = 0.1, 12.5 * math.pi
PROFILE = plan_snap_profile(0.03, 0.125, 5.0, 500.0, 1e5, t0=0.01)
SCAN = PROFILE.scan_interval
ZOH_RIGID_ERROR = 5.0 * TS**2 / 24  # a_max Ts^2/24: midpoint rule of a held force
FEEDFORWARD = {
    "acc": (AccelerationFeedforward, {}),
    "acc0": (AccelerationFeedforward, {"advance": 0.0}),
    "lti": (SnapLTIFeedforward, {}),
    "lti_r": (SnapLTIFeedforward, {"r_nominal": 0.1}),
    "ltv": (SnapLTVFeedforward, {}),
    "ci": (ComplianceInverseFeedforward, {}),
    "ci0": (ComplianceInverseFeedforward, {"advance": 0.0}),
    "res": (ResonantFeedforward, {}),
    "res0": (ResonantFeedforward, {"advance": 0.0}),
}


def eq22(r: np.ndarray | float) -> np.ndarray | float:
    """C(r) of the default beam, docs/model.md section 3 (eq. 22) [m/N]."""
    return 1e-6 * (-(10 / 24) * r**4 + r**3 - (9 / 10) * r**2 + 81 / 1250)


def r_p(t: np.ndarray) -> np.ndarray:
    """The paper's POI (eq. 23)."""
    return R0 * (1.0 - np.cos(W * t))


@numba.njit
def cosine_poi(t: float) -> tuple[float, float, float]:
    """The paper's POI written as a user's function, for poi_function."""
    return R0 * (1 - math.cos(W * t)), R0 * W * math.sin(W * t), R0 * W * W * math.cos(W * t)


def wire(d: Diagram, name: str, block: object, ref: str = "sp", poi: str = "poi") -> None:
    """Add a feedforward block fed by the setpoint `ref` and the POI block `poi`."""
    d.add(name, block)  # type: ignore[arg-type]
    d.connect(f"{ref}.ref", f"{name}.ref")
    d.connect(f"{poi}.poi", f"{name}.poi")


@pytest.fixture(scope="module")
def system() -> System:
    """Every feedforward block on the default scenario, and ZOH double integrators after two."""
    d = Diagram("feedforward")
    d.add("sp", Setpoint())
    d.add("poi", PoiCosine())
    d.add("poi_f", PoiFunction(function=cosine_poi))
    for name, (kind, values) in FEEDFORWARD.items():
        wire(d, name, kind(**values))
    wire(d, "res_f", ResonantFeedforward(), poi="poi_f")
    for name in ("acc", "acc0"):
        d.add(f"rigid_{name}", "lti", num=[1.0], den=[M, 0.0, 0.0])  # 1/(m s^2), exact ZOH
        d.connect(f"{name}.u", f"rigid_{name}.u")
    return d.build(Ts=TS, t_end=T_END)


@pytest.fixture(scope="module")
def run(system: System) -> Results:
    """The run to T_END."""
    return system.run(t_end=T_END)


def reference(t: np.ndarray) -> np.ndarray:
    """[y_d, v, a, j, s] at times t, shape (5, t.size)."""
    return PROFILE.evaluate(t)


def test_acceleration_feedforward_is_m_a_at_the_advanced_time(run: Results) -> None:
    """u_k = m a_d(t_k + Ts/2) by default, m a_d(t_k) with advance 0."""
    t = run.t
    np.testing.assert_allclose(run["acc.u"], M * reference(t + TS / 2)[2], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(run["acc0.u"], M * reference(t)[2], rtol=1e-13, atol=1e-15)


def test_half_sample_advance_removes_the_zoh_delay(run: Results) -> None:
    """On a ZOH double integrator: error v Ts/2 (6.25 um) in the scan with advance 0; with
    Ts/2 only the midpoint-rule error a Ts^2/24 while accelerating, and none in the scan."""
    t = run.t
    scan = (t >= SCAN[0]) & (t < SCAN[1])
    naive = run["rigid_acc0.y"] - reference(t)[0]
    advanced = run["rigid_acc.y"] - reference(t)[0]
    np.testing.assert_allclose(naive[scan], -0.125 * TS / 2, rtol=1e-8)
    assert np.abs(advanced).max() < 1.01 * ZOH_RIGID_ERROR
    assert np.abs(advanced[scan]).max() < 1e-14


def test_snap_lti_uses_the_time_mean_or_the_nominal_compliance(run: Results) -> None:
    """C0 = mean of C(r_p(t)) over [0, t_end] (quad of eq. 22; the block's grid has 2001
    points), or C(r_nominal)."""
    t = run.t + TS / 2
    _, _, a, _, s = reference(t)
    snapping = np.abs(s) > 0
    C0 = (M * a - run["lti.u"])[snapping] / (M**2 * s[snapping])
    mean = quad(lambda x: eq22(r_p(x)), 0.0, T_END, epsabs=1e-20, limit=200)[0] / T_END
    np.testing.assert_allclose(C0, mean, rtol=1e-6)
    np.testing.assert_allclose(run["lti_r.u"], M * a - M**2 * eq22(0.1) * s, rtol=1e-12, atol=1e-15)


def test_snap_ltv_follows_the_compliance_along_the_poi(run: Results) -> None:
    """u = m a - m^2 C(r_p(t)) s, everything at t_k + Ts/2."""
    t = run.t + TS / 2
    _, _, a, _, s = reference(t)
    expected = M * a - M**2 * eq22(r_p(t)) * s
    np.testing.assert_allclose(run["ltv.u"], expected, rtol=1e-12, atol=1e-16)


@pytest.mark.parametrize(
    ("name", "law", "advance"),
    [("ci", COMPLIANCE_INVERSE, TS / 2), ("res", RESONANT, TS / 2), ("res0", RESONANT, 0.0)],
)
def test_ltv_blocks_run_the_inverse_of_the_math_module(
    run: Results, name: str, law: int, advance: float
) -> None:
    """The block's u is ltv_feedforward_samples from rest at the advance, 4 RK4 substeps."""
    inverse = make_ltv_inverse(law, BEAM, PROFILE.phase_table, zeta_s=ZETA_S)
    expected = COSINE_LTV.samples(inverse, advance, TS, run.t.size, 4)
    np.testing.assert_allclose(run[f"{name}.u"], expected, rtol=1e-12, atol=1e-15)


def _held_force_model(u: np.ndarray, resonant: bool) -> tuple[np.ndarray, np.ndarray]:
    """(y - y_d, flexible part) mid-sample of the model inverted, u held over each sample.

    States [y_rb, y_rb', q, q'] with m y_rb'' = u and, for the resonant model,
    q'' + 2 zeta w q' + w^2 q = w^2 u (w = omega_1); y = y_rb + C(r_p(t)) (q or u).
    """
    A = np.zeros((5, 5))
    A[0, 1], A[1, 4] = 1.0, 1.0 / M
    if resonant:
        A[2, 3], A[3, 2], A[3, 3], A[3, 4] = 1.0, -(OMEGA_1**2), -2 * ZETA_S * OMEGA_1, OMEGA_1**2
    half = expm(A * TS / 2)
    x, middle = np.zeros(5), np.empty((u.size, 5))
    for k, force in enumerate(u):
        x[4] = force
        middle[k] = x = half @ x
        x = half @ x
    t = np.arange(u.size) * TS + TS / 2
    flexible = eq22(r_p(t)) * (middle[:, 2] if resonant else u)
    return middle[:, 0] + flexible - reference(t)[0], flexible


@pytest.mark.parametrize(("name", "resonant"), [("ci", False), ("res", True)])
def test_held_inverse_force_recovers_the_reference(run: Results, name: str, resonant: bool) -> None:
    """The inverted model under the block's ZOH force meets y_d mid-sample to a Ts^2/24 (the
    rigid body's midpoint rule, 2 nm while accelerating, < 1e-10 m in the scan); with
    advance 0 it lags by v Ts/2."""
    error, flexible = _held_force_model(run[f"{name}.u"], resonant)
    t = run.t + TS / 2
    scan = (t >= SCAN[0]) & (t < SCAN[1])
    assert np.abs(flexible).max() > 1e-7  # a flexible part worth inverting (0.15 um)
    assert np.abs(error).max() < 1.01 * ZOH_RIGID_ERROR
    assert np.abs(error[scan]).max() < 1e-10
    naive, _ = _held_force_model(run[f"{name}0.u"], resonant)
    np.testing.assert_allclose(naive[scan], -0.125 * TS / 2, rtol=1e-5)


def test_poi_function_drives_the_same_inverse(run: Results) -> None:
    """A poi_function with the cosine's formula gives the cosine-driven force."""
    np.testing.assert_allclose(run["res_f.u"], run["res.u"], rtol=1e-13, atol=1e-16)


def test_reference_starting_before_the_advance_is_refused() -> None:
    """The LTV inverse starts at rest at t = advance: a setpoint at t0 = 0 would have moved."""
    d = Diagram("early")
    d.add("sp", Setpoint(t0=0.0))
    d.add("poi", PoiCosine())
    wire(d, "ff", ResonantFeedforward())
    with pytest.raises(BuildError, match="t0 >= advance") as error:
        d.build(Ts=TS)
    assert error.value.key == "ff.ref"


FAR_R0 = 0.25  # r_p sweeps to 0.5 m, beyond the zero of C at 0.323 m


def far_diagram(feedforward: object, t_end: float | None = T_END) -> Diagram:
    """One feedforward block on a POI that sweeps to 0.5 m."""
    d = Diagram("far")
    d.add("sp", Setpoint())
    d.add("poi", PoiCosine(r0=FAR_R0))
    wire(d, "ff", feedforward)
    return d


def _number(message: str, label: str) -> float:
    """The number after `label = ` in a message."""
    tail = message.split(f"{label} = ", 1)[1]
    return float(tail.split()[0])


def test_infeasible_resonant_model_is_a_build_error() -> None:
    """omega_1 with C < 0 beyond 0.32 m: D vanishes; the error names t, r_p and the bound."""
    bound = 1.0 / math.sqrt(-M * eq22(2 * FAR_R0))
    r_bad = brentq(lambda r: 1.0 + OMEGA_1**2 * M * eq22(r), 0.32, 0.5, xtol=1e-14)
    for t_end in (T_END, None):  # the run, or one POI period
        with pytest.raises(BuildError, match="infeasible") as error:
            far_diagram(ResonantFeedforward()).build(Ts=TS, t_end=t_end)
        assert error.value.key == "ff.omega_s"
        message = str(error.value)
        assert _number(message, "r_p") == pytest.approx(r_bad, rel=1e-6)
        assert _number(message, "from t") == pytest.approx(
            math.acos(1 - r_bad / FAR_R0) / W, rel=1e-6
        )
        assert _number(message, "admissible omega_s") == pytest.approx(bound, rel=1e-6)


def test_singular_compliance_inverse_is_a_build_error() -> None:
    """Eq. 6 divides by C, which crosses zero at 0.323 m: the error names t and r_p."""
    r_zero = brentq(eq22, 0.3, 0.35, xtol=1e-15)
    with pytest.raises(BuildError, match="singular") as error:
        far_diagram(ComplianceInverseFeedforward()).build(Ts=TS, t_end=T_END)
    assert error.value.key == "ff.poi"
    assert _number(str(error.value), "r_p") == pytest.approx(r_zero, rel=1e-6)


def test_set_param_checks_feasibility_again() -> None:
    """A feasible omega_s builds; changing it past the bound on a simulator is refused."""
    bound = 1.0 / math.sqrt(-M * eq22(2 * FAR_R0))
    system = far_diagram(ResonantFeedforward(omega_s=0.9 * bound)).build(Ts=TS, t_end=T_END)
    simulator = system.simulator()
    simulator.set_param("ff.zeta_s", 0.2)
    with pytest.raises(BuildError, match="infeasible") as error:
        simulator.set_param("ff.omega_s", 1.1 * bound)
    assert error.value.key == "ff.omega_s"


def test_inputs_must_come_from_setpoint_and_poi_blocks() -> None:
    """A signal in place of the setpoint (or POI) block is refused, naming what drives it."""
    d = Diagram("wrong")
    d.add("c", "constant", value=[0.0, 0.0, 0.0, 0.0, 0.0])
    d.add("poi", PoiCosine())
    d.add("ff", SnapLTVFeedforward())
    d.connect("c.y", "ff.ref")
    d.connect("poi.poi", "ff.poi")
    with pytest.raises(BuildError, match=r"setpoint block.*c\.y \(constant\)") as error:
        d.build(Ts=TS)
    assert error.value.key == "ff.ref"
    d = Diagram("wrong_poi")
    d.add("sp", Setpoint())
    d.add("c", "constant", value=[0.1, 0.0, 0.0])
    d.add("ff", ResonantFeedforward())
    d.connect("sp.ref", "ff.ref")
    d.connect("c.y", "ff.poi")
    with pytest.raises(BuildError, match="POI block") as error:
        d.build(Ts=TS)
    assert error.value.key == "ff.poi"


NEAR_GAP = 3e-4  # r_p peaks 0.3 mm short of the zero of C: 1/sqrt(m C) reaches 1.5e5 rad/s


def near_system(divergence_ratio: float) -> System:
    """The compliance inverse on a POI that nearly reaches the zero of C (feasible at build)."""
    r_zero = brentq(eq22, 0.3, 0.35, xtol=1e-15)
    d = Diagram("near")
    d.add("sp", Setpoint())
    d.add("poi", PoiCosine(r0=(r_zero - NEAR_GAP) / 2))
    wire(d, "ff", ComplianceInverseFeedforward(divergence_ratio=divergence_ratio))
    return d.build(Ts=TS, t_end=T_END)


def test_compliance_inverse_near_its_singularity_gets_the_substeps_it_needs() -> None:
    """At the POI's peak C' = 0, so eq. 6's eigenvalues are +-i omega, omega^2 = (1 + m C'')/(m C):
    1.5e5 rad/s there. RK4 is stable to h omega = 2 sqrt 2 on the imaginary axis; with the
    margin 1.25 that takes ceil(1.25 Ts omega / 2 sqrt 2) = 7 substeps, which the build chooses
    and says. 4 substeps diverged (the guard stopped the run at 0.07 s); 7 keep u bounded."""
    r0 = (brentq(eq22, 0.3, 0.35, xtol=1e-15) - NEAR_GAP) / 2
    r_peak, rdd_peak = 2 * r0, -r0 * W**2
    C, C_r = eq22(r_peak), 1e-6 * (-(10 / 6) * r_peak**3 + 3 * r_peak**2 - (9 / 5) * r_peak)
    omega = math.sqrt((1 + M * C_r * rdd_peak) / (M * C))
    expected = math.ceil(1.25 * TS * omega / (2 * math.sqrt(2)))
    assert expected == 7
    with pytest.warns(UserWarning, match=rf"ff: {expected} RK4 substeps per sample"):
        system = near_system(100.0)
    assert system.blocks["ff"].chosen_substeps == expected
    u = system.run(t_end=T_END)["ff.u"]
    assert np.all(np.abs(u) <= 1.1 * M * 5.0)  # m max|a_d| and small terms: nothing runs away


def paper_system(feedforward: object) -> System:
    """One feedforward block on the paper's setpoint and POI."""
    d = Diagram("paper_ff")
    d.add("sp", Setpoint())
    d.add("poi", PoiCosine())
    wire(d, "ff", feedforward)
    return d.build(Ts=TS, t_end=T_END)


def test_guard_stops_the_run_naming_the_force() -> None:
    """A force beyond divergence_ratio m max|a_d| is written as NaN, which stops the run naming
    ff.u with the samples before it kept: at 0.5, at the first sample where m a_d(t_k + Ts/2)
    passes 0.5 m a_max (u differs from m a_d by 1e-3 of a sample's change), and of u unguarded."""
    guarded, unguarded = (
        paper_system(ResonantFeedforward(divergence_ratio=ratio)) for ratio in (0.5, 1e200)
    )
    with pytest.raises(SimulationError, match=r"non-finite output ff\.u") as error:
        guarded.run(t_end=T_END)
    assert error.value.key == "ff.u"
    kept = error.value.results["ff.u"]
    free = unguarded.run(t_end=T_END)["ff.u"]
    assert kept.size == np.flatnonzero(np.abs(free) > 0.5 * M * 5.0)[0]
    np.testing.assert_array_equal(kept, free[: kept.size])
    t = np.arange(T_END / TS) * TS
    crossing = np.flatnonzero(M * reference(t + TS / 2)[2] > 0.5 * M * 5.0)[0]
    assert kept.size == crossing


@pytest.mark.parametrize(
    ("make", "key"),
    [
        (lambda: AccelerationFeedforward(advance=-1e-5), "advance"),
        (lambda: AccelerationFeedforward(mass=0.0), "mass"),
        (lambda: SnapLTIFeedforward(r_nominal=0.7), "r_nominal"),
        (lambda: SnapLTIFeedforward(r_nominal=[0.1, 0.2]), "r_nominal"),
        (lambda: SnapLTVFeedforward(E=0.0), "E"),
        (lambda: ResonantFeedforward(omega_s=-1.0), "omega_s"),
        (lambda: ResonantFeedforward(k1_form="paper"), "k1_form"),
        (lambda: ComplianceInverseFeedforward(divergence_ratio=0.0), "divergence_ratio"),
    ],
)
def test_invalid_parameters_name_the_parameter(make: object, key: str) -> None:
    """Bad advance, mass, nominal position, beam or model: a BuildError keyed by the name."""
    with pytest.raises(BuildError) as error:
        make()  # type: ignore[operator]
    assert error.value.key == key


def test_optional_numbers_left_out_are_derived() -> None:
    """advance, mass and omega_s left out (or given empty) are derived from the rest."""
    for block in (AccelerationFeedforward(), AccelerationFeedforward(advance=[], mass=[])):
        assert block.advance is None and block.mass is None
        assert block.advance_time(2e-4) == 1e-4
        assert block.model_mass() == pytest.approx(M)
    assert AccelerationFeedforward(advance=0.0, mass=2.0).model_mass() == 2.0
    assert ResonantFeedforward().resonance() == (pytest.approx(OMEGA_1), ZETA_S)
    assert ResonantFeedforward(omega_s=5e3).resonance() == (5e3, ZETA_S)
