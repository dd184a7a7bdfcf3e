"""Explicit PID gains of any structure (P, PI, PD, PID, with or without the low-pass) against
the analytic C(s) under the Tustin map, and the values an explicit PID would leave unused."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal

from blocks import BuildError, Diagram, Results
from controllers.pid_blocks import PID

TS = 1e-4
KP, KI, KD, WD, WL, ZETA = 2e4, 3e5, 40.0, 2e3, 5e3, 0.7
OMEGA = np.logspace(0, math.log10(0.95 * math.pi / TS), 60)  # rad/s, up to near Nyquist
ERROR = np.random.default_rng(7).normal(size=400) * 1e-6

STRUCTURES = {
    "P": ({"kp": KP}, 0),
    "PI": ({"kp": KP, "ki": KI}, 1),
    "PD": ({"kp": KP, "kd": KD, "derivative_pole": WD}, 1),
    "PID": ({"kp": KP, "ki": KI, "kd": KD, "derivative_pole": WD}, 2),
    "P+LP": ({"kp": KP, "lowpass": WL}, 2),
    "PI+LP": ({"kp": KP, "ki": KI, "lowpass": WL}, 3),
    "PID+LP": ({"kp": KP, "ki": KI, "kd": KD, "derivative_pole": WD, "lowpass": WL}, 4),
}


def analytic(gains: dict[str, float], s: np.ndarray) -> np.ndarray:
    """C(s) = (kp + ki/s + kd s/(1 + s/w_d)) w_lp^2/(s^2 + 2 zeta w_lp s + w_lp^2), absent: 0/1."""
    c = gains.get("kp", 0.0) + gains.get("ki", 0.0) / s
    if "kd" in gains:
        c = c + gains["kd"] * s / (1 + s / gains["derivative_pole"])
    if "lowpass" in gains:
        wl = gains["lowpass"]
        c = c * wl**2 / (s**2 + 2 * ZETA * wl * s + wl**2)
    return c


@pytest.mark.parametrize("structure", STRUCTURES)
def test_discretised_pid_is_the_tustin_map_of_its_c_of_s(structure: str) -> None:
    """C(e^{j w Ts}) = C(s) at s = (2/Ts) j tan(w Ts/2), with one state per s-order of C(s)."""
    gains, order = STRUCTURES[structure]
    pid = PID(**gains)
    assert pid.n_states() == order
    arrays = pid.kernel_params(TS)  # what the kernels run
    system = tuple(arrays[name] for name in "ABCD")
    _, response = scipy.signal.dfreqresp((*system, TS), w=OMEGA * TS)
    expected = analytic(gains, 2j / TS * np.tan(OMEGA * TS / 2))
    np.testing.assert_allclose(response, expected, rtol=1e-8)


@pytest.fixture(scope="module")
def run() -> Results:
    """A P (no state) and a PI (one state) on one random error sequence."""
    d = Diagram("low_order_pids")
    d.add("e", "table", values=ERROR)
    d.add("p", PID(kp=KP))
    d.add("pi", PID(kp=KP, ki=KI))
    for name in ("p", "pi"):
        d.connect("e.y", f"{name}.e")
    return d.build(Ts=TS).run(samples=ERROR.size)


def test_p_controller_runs_as_a_static_gain(run: Results) -> None:
    """u[k] = kp e[k]."""
    np.testing.assert_allclose(run["p.u"], KP * ERROR, rtol=1e-14)


def test_pi_controller_runs_the_trapezoidal_recursion(run: Results) -> None:
    """Tustin of kp + ki/s: u[k] = u[k-1] + kp (e[k] - e[k-1]) + ki Ts/2 (e[k] + e[k-1])."""
    expected = np.zeros_like(ERROR)
    previous_u = previous_e = 0.0
    for k, e in enumerate(ERROR):
        previous_u = previous_u + KP * (e - previous_e) + KI * TS / 2 * (e + previous_e)
        expected[k], previous_e = previous_u, e
    np.testing.assert_allclose(run["pi.u"], expected, rtol=1e-9, atol=1e-12 * KP)


@pytest.mark.parametrize(
    ("values", "key"),
    [
        ({"kd": KD}, "derivative_pole"),  # kd s alone is improper
        ({"lowpass": WL}, "lowpass"),  # a corner with no gain: not loop shaping either
        ({"derivative_pole": WD}, "derivative_pole"),
        ({"kp": KP, "derivative_pole": WD}, "derivative_pole"),  # no derivative to filter
        ({"kp": KP, "kd": 0.0, "derivative_pole": WD}, "derivative_pole"),
        ({"kp": KP, "lowpass_damping": 0.5}, "lowpass_damping"),  # no low-pass to damp
        ({"kp": KP, "crossover_hz": 50.0}, "crossover_hz"),  # loop shaping, unused
        ({"ki": KI, "mass": 2.0}, "mass"),
    ],
)
def test_a_value_explicit_gains_would_not_use_is_refused(values: dict, key: str) -> None:
    """Every given value is used or refused with a BuildError naming it."""
    with pytest.raises(BuildError) as error:
        PID(**values)
    assert error.value.key == key


def pid_loop(**gains: float) -> Diagram:
    """A step error into an explicit PID, its force logged."""
    d = Diagram()
    d.add("e", "step", step_time=0.0)
    d.add("fb", "pid", **gains)
    d.connect("e.y", "fb.e")
    d.log("fb.u")
    return d


def test_a_new_gain_of_the_same_order_runs_on_and_a_new_order_is_refused() -> None:
    """A gain changed in a running simulation gives the response of a PID built with it (same
    order: same arrays, same loop); giving a gain that was left out changes the order of C(s)
    and is refused with 'rebuild' before anything changes."""
    gains = {"kp": KP, "ki": KI}
    sim = pid_loop(**gains).build(Ts=TS).simulator()
    sim.advance(50)
    sim.set_param("fb.ki", 2 * KI)
    sim.advance(50)
    rebuilt = pid_loop(kp=KP, ki=2 * KI).build(Ts=TS).simulator()
    rebuilt.advance(50)
    state = sim.state("fb")
    with pytest.raises(BuildError, match="rebuild") as error:
        sim.set_param("fb.lowpass", WL)
    assert error.value.key == "fb.lowpass"
    np.testing.assert_array_equal(sim.state("fb"), state)  # nothing changed
    before = sim.results()["fb.u"]
    # the second half integrates the error with 2 ki: its slope per sample doubles
    slope_before = before[49] - before[48]
    slope_after = before[99] - before[98]
    assert slope_after == pytest.approx(2 * slope_before, rel=1e-9)
    np.testing.assert_allclose(
        rebuilt.results()["fb.u"][49] - rebuilt.results()["fb.u"][48], slope_after, rtol=1e-9
    )
    assert PID(kp=KP).n_states() == 0
    assert PID(kp=KP, ki=KI).n_states() == 1
    assert PID().n_states() == 4


@pytest.mark.parametrize(
    ("values", "key"),
    [
        ({"crossover_hz": 0.0}, "crossover_hz"),
        ({"kp": KP, "lowpass": -1.0}, "lowpass"),
        ({"prewarp_hz": -5.0}, "prewarp_hz"),
    ],
)
def test_non_positive_corners_are_refused_by_name(values: dict[str, float], key: str) -> None:
    with pytest.raises(BuildError, match=r"must be > 0") as error:
        PID(**values)
    assert error.value.key == key
