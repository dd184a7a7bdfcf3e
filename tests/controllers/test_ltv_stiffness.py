"""RK4 substeps of the LTV inverses, chosen at build from the stiffness of their ODE.

The case: the paper scenario with the POI swept to 0.4 m (r0 = 0.2), where eq. 16 admits
omega_s < 1/sqrt(-m C(0.4)) = 9118 rad/s, and omega_s = 9100: D = 1 + omega_s^2 m C(t) falls to
0.004 at the POI's peaks, the resonant inverse's ODE stiffens, and 4 RK4 substeps diverge.
Independent references: the default beam's closed-form C(r) (the paper's eq. 22), the inverse's
k1, k2 (eq. 11-13, k1 corrected), numpy's eigenvalues of A(t) = [[0, 1], [k2, k1]], and RK4's
amplification polynomial.
"""

from __future__ import annotations

import math
import warnings

import numba
import numpy as np
import pytest
from numpy.polynomial import Polynomial

from blocks import BuildError, System
from controllers.ltv import (
    COMPLIANCE_INVERSE,
    RESONANT,
    RESONANT_PRINTED_K1,
    compliance_inverse_rhs,
    gains_at_state,
    inverse_gains,
    resonant_rhs,
)
from controllers.ltv_blocks import ResonantFeedforward
from controllers.poi_blocks import PoiCosine, PoiFunction
from controllers.stiffness import inverse_eigenvalues, rk4_stability_radius
from ltvff.metrics import error_metrics
from ltvff.study import load_scenario
from plants.parameters import BeamParameters

M = BeamParameters().mass
TS = 1e-4
T_END = 0.34
SCAN = (0.05, 0.25)
R0, W = 0.2, 12.5 * math.pi  # r_p sweeps [0, 0.4] m, peaking at t = 0.08 and 0.24 s
OMEGA_S, ZETA_S = 9100.0, 0.15
STIFF = [f"blocks.poi.r0={R0}", f"blocks.ff.omega_s={OMEGA_S}"]
EQ22 = Polynomial([81 / 1250, 0.0, -9 / 10, 1.0, -10 / 24]) * 1e-6  # C(r) [m/N], eq. 22


def rk4_factor(z: np.ndarray) -> np.ndarray:
    """|R(z)|, R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24: what one RK4 step does to y' = lambda y."""
    return np.abs(1.0 + z + z**2 / 2.0 + z**3 / 6.0 + z**4 / 24.0)


def compliance_in_time(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """C, C', C'' along r_p(t) = r0 (1 - cos(W t)) (chain rule)."""
    r = R0 * (1.0 - np.cos(W * t))
    rd, rdd = R0 * W * np.sin(W * t), R0 * W * W * np.cos(W * t)
    C_r, C_rr = EQ22.deriv(1)(r), EQ22.deriv(2)(r)
    return EQ22(r), C_r * rd, C_rr * rd * rd + C_r * rdd


def model_jacobian(t: np.ndarray) -> np.ndarray:
    """A(t) = [[0, 1], [k2, k1]] of the resonant inverse (eq. 11-13), shape (t.size, 2, 2)."""
    C, Cd, Cdd = compliance_in_time(t)
    D = 1.0 + OMEGA_S**2 * M * C
    A = np.zeros((t.size, 2, 2))
    A[:, 0, 1] = 1.0
    A[:, 1, 0] = -(OMEGA_S**2) * (1.0 + M * Cdd) / D
    A[:, 1, 1] = -2.0 * OMEGA_S * (ZETA_S + OMEGA_S * M * Cd) / D
    return A


def trajectory_eigenvalues() -> np.ndarray:
    """numpy's eigenvalues of A(t) over every time the block evaluates, [0, T_END + 1.5 Ts],
    finely near the POI's peaks, where D is smallest."""
    coarse = np.linspace(0.0, T_END + 1.5 * TS, 40_001)
    peaks = [np.linspace(t - 5e-4, t + 5e-4, 100_001) for t in (np.pi / W, 3 * np.pi / W)]
    return np.linalg.eigvals(model_jacobian(np.concatenate([coarse, *peaks]))).ravel()


def fewest_stable_substeps(lam: np.ndarray, margin: float) -> int:
    """The fewest n with |R(margin (Ts / n) lambda)| <= 1 for every lambda, counted up from 1."""
    n = 1
    while np.any(rk4_factor(margin * (TS / n) * lam) > 1.0):
        n += 1
    return n


def build(overrides: list[str]) -> tuple[System, list[str]]:
    """The paper scenario with overrides, built, and the warnings the build gave."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        system = load_scenario(None, overrides).build()
    return system, [str(w.message) for w in caught]


def scan_max_abs_e(system: System) -> float:
    """Max |e| over the scan of a run to T_END."""
    results = system.run(t_end=T_END, progress=False)
    return error_metrics(results.t, results["err.y"], SCAN)["scan_max_abs_e"]


@pytest.fixture(scope="module")
def auto() -> tuple[System, list[str]]:
    """The stiff design with substeps auto (the default)."""
    return build(STIFF)


@pytest.fixture(scope="module")
def eigenvalues() -> np.ndarray:
    """The eigenvalues of the stiff design's A(t) along its trajectory."""
    return trajectory_eigenvalues()


def test_the_stiff_admissible_design_runs_as_with_many_substeps(auto, eigenvalues) -> None:
    """It stopped at t = 0.0791 s with 4 substeps; auto runs it, and its scan max |e| is that of
    64 fixed substeps (0.28 nm) within 1%. The build says how many, where and the |lambda|."""
    system, said = auto
    chosen = system.blocks["ff"].chosen_substeps
    assert 5 <= chosen <= 64
    stiff = f"ff: {chosen} RK4 substeps per sample (the inverse is stiff near t = 0.08 s: "
    assert len(said) == 1 and said[0].startswith(stiff)
    lam = float(said[0].split("|lambda| = ")[1].split()[0])
    assert lam == pytest.approx(np.abs(eigenvalues).max(), rel=1e-3)
    fixed, _ = build([*STIFF, "blocks.ff.substeps=64"])
    assert fixed.blocks["ff"].chosen_substeps == 64
    reference = scan_max_abs_e(fixed)
    assert 0.25e-9 < reference < 0.31e-9
    assert scan_max_abs_e(system) == pytest.approx(reference, rel=0.01)


def test_auto_is_the_fewest_substeps_stable_with_the_margin(auto, eigenvalues) -> None:
    """All of the design's eigenvalues have Re < 0, and auto's h = Ts / n keeps R(1.25 h lambda)
    (so also R(h lambda)) inside |R| <= 1 along the whole trajectory; n - 1 would not."""
    n = auto[0].blocks["ff"].chosen_substeps
    assert np.all(eigenvalues.real < 0.0)
    assert np.all(rk4_factor(1.25 * (TS / n) * eigenvalues) <= 1.0)
    assert np.all(rk4_factor((TS / n) * eigenvalues) <= 1.0)
    assert np.any(rk4_factor(1.25 * (TS / (n - 1)) * eigenvalues) > 1.0)
    assert n == fewest_stable_substeps(eigenvalues, 1.25)


@pytest.mark.parametrize(
    "overrides",
    [[], ['blocks.ff.k1_form="printed"'], ['blocks.ff.type="ff_compliance_ltv"']],
    ids=["resonant_ltv", "resonant_ltv_printed", "compliance_ltv"],
)
def test_the_paper_design_keeps_four_substeps(overrides: list[str]) -> None:
    """The paper scenario's LTV inverses need fewer than 4: auto runs them with 4, silently."""
    system, said = build(overrides)
    assert system.blocks["ff"].chosen_substeps == 4
    assert not [message for message in said if "RK4" in message]


def test_too_few_given_substeps_are_refused_naming_the_need(eigenvalues) -> None:
    """substeps = 8 on the stiff design: refused at build, keyed blocks.ff.substeps, with the
    fewest that are stable; a count of at least that is taken as given."""
    needed = fewest_stable_substeps(eigenvalues, 1.25)
    with pytest.raises(BuildError, match=rf"unstable: .*substeps >= {needed}\b") as error:
        load_scenario(None, [*STIFF, "blocks.ff.substeps=8"]).build()
    assert error.value.key == "blocks.ff.substeps"


def test_a_design_too_stiff_for_the_cap_is_refused_naming_omega_s() -> None:
    """1e-7 below eq. 16's bound D falls to 2e-7: |lambda| ~ 2 zeta omega_s / D = 1.4e10 rad/s
    would need ~6e5 substeps, beyond 10^4: refused, keyed omega_s."""
    bound = 1.0 / math.sqrt(-M * EQ22(2 * R0))
    overrides = [f"blocks.poi.r0={R0}", f"blocks.ff.omega_s={bound * (1 - 1e-7)!r}"]
    with pytest.raises(BuildError, match=r"too stiff .* more than the 10000 allowed") as error:
        load_scenario(None, overrides).build()
    assert error.value.key == "blocks.ff.omega_s"


def test_set_param_chooses_the_substeps_again(auto) -> None:
    """omega_s changed to 9100 on a simulator built with omega_1 (4 substeps) runs as the stiff
    design built directly."""
    simulator = load_scenario(None, [f"blocks.poi.r0={R0}"]).build().simulator()
    with pytest.warns(UserWarning, match="RK4 substeps per sample"):
        simulator.set_param("ff.omega_s", OMEGA_S)
    simulator.advance(auto[0].samples_for(T_END))
    direct = auto[0].run(t_end=T_END, progress=False)
    np.testing.assert_array_equal(simulator.results()["ff.u"], direct["ff.u"])


def fd_jacobian(rhs) -> np.ndarray:
    """The Jacobian of x' = rhs(x0, x1) at rest by central differences (exact: rhs is linear)."""
    columns = []
    for step in ((1.0, 0.0), (0.0, 1.0)):
        ahead = np.array(rhs(step[0], step[1]))
        behind = np.array(rhs(-step[0], -step[1]))
        columns.append((ahead - behind) / 2.0)
    return np.array(columns).T


def law_rhs(law: int, ydd: float, C: float, Cd: float, Cdd: float):
    """x' of the law's ODE as the kernels compute it, as a function of the state (x0, x1)."""
    if law == COMPLIANCE_INVERSE:
        return lambda x0, x1: compliance_inverse_rhs(x0, x1, ydd, C, Cd, Cdd, M)
    printed = law == RESONANT_PRINTED_K1
    return lambda x0, x1: resonant_rhs(x0, x1, ydd, C, Cd, Cdd, M, OMEGA_S, ZETA_S, printed)


@pytest.mark.parametrize("law", [COMPLIANCE_INVERSE, RESONANT, RESONANT_PRINTED_K1])
def test_eigenvalue_formula_is_that_of_the_integrated_ode(law: int) -> None:
    """k1/2 +- sqrt(k1^2/4 + k2) are numpy's eigenvalues of the Jacobian of the ODE the kernels
    integrate, at times across the sweep and next to D's minimum."""
    for t in (0.0123, 0.05, 0.0795, np.pi / W):
        C, Cd, Cdd = (float(v) for v in compliance_in_time(np.array(t)))
        jacobian = fd_jacobian(law_rhs(law, 3.0, C, Cd, Cdd))
        expected = np.sort_complex(np.linalg.eigvals(jacobian))
        formula = inverse_eigenvalues(*inverse_gains(law, C, Cd, Cdd, M, OMEGA_S, ZETA_S))
        scale = np.abs(expected).max()
        np.testing.assert_allclose(np.sort_complex(formula), expected, rtol=0, atol=1e-9 * scale)


@pytest.mark.parametrize("law", [COMPLIANCE_INVERSE, RESONANT, RESONANT_PRINTED_K1])
def test_the_gains_at_one_poi_state_are_those_of_eq22_along_the_poi(law: int) -> None:
    """The refinements' scalar gains (C(r) by the kernels' Horner scheme, the chain rule) at
    the POI's state equal the gains of the closed-form C(r) of eq. 22 along r_p(t)."""
    for t in (0.0123, 0.05, 0.0795, np.pi / W):
        state = R0 * (1.0 - np.cos(W * t)), R0 * W * np.sin(W * t), R0 * W * W * np.cos(W * t)
        mine = gains_at_state(law, state, EQ22.coef, (M, OMEGA_S, ZETA_S))
        expected = inverse_gains(law, *compliance_in_time(np.array(t)), M, OMEGA_S, ZETA_S)
        np.testing.assert_allclose(mine, np.array(expected, dtype=float), rtol=1e-11)


def test_stability_radius_is_rk4s() -> None:
    """On the negative real axis R(x) = 1 at the real root of x^3 + 4 x^2 + 12 x + 24 (-2.785);
    on the imaginary axis |R(iy)|^2 = 1 - y^6/72 + y^8/576 = 1 at y = 2 sqrt 2."""
    real_root = next(r.real for r in np.roots([1, 4, 12, 24]) if abs(r.imag) < 1e-12)
    radii = rk4_stability_radius(np.array([-1.0, 1j, -1j, -3.0 + 0j]))
    np.testing.assert_allclose(radii, [-real_root, 8**0.5, 8**0.5, -real_root], rtol=1e-12)


def test_substeps_takes_auto_or_a_count() -> None:
    """A word other than auto is refused, naming the parameter and both valid forms."""
    assert ResonantFeedforward(substeps="auto").substeps == "auto"
    assert ResonantFeedforward(substeps=16).substeps == 16
    with pytest.raises(BuildError, match="or 'auto'") as error:
        ResonantFeedforward(substeps="fast")
    assert error.value.key == "substeps"


@numba.njit
def swept_poi(t: float) -> tuple[float, float, float]:
    """The stiff design's POI written as a user's function."""
    return R0 * (1 - math.cos(W * t)), R0 * W * math.sin(W * t), R0 * W * W * math.cos(W * t)


def test_poi_states_are_the_position_and_its_derivatives() -> None:
    """What the stiffness scan reads from a POI block: r_p, r_p', r_p'' of r0 (1 - cos(W t)),
    vectorised for poi_cosine, per time for a poi_function, in the shape of t."""
    t = np.linspace(0.0, 0.3, 12).reshape(3, 4)
    expected = (R0 * (1 - np.cos(W * t)), R0 * W * np.sin(W * t), R0 * W * W * np.cos(W * t))
    for poi in (PoiCosine(r0=R0, omega=W), PoiFunction(function=swept_poi)):
        for got, want in zip(poi.states(t), expected, strict=True):
            assert got.shape == t.shape
            np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-15)
