"""Discrete-time semantics against answers known independently of the engine."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from blocks import Diagram

from .helpers import assert_same_results, build_both, p_loop, run

Ts = 1e-2


def ramp_into(method: str) -> Diagram:
    d = Diagram("ramp_integral")
    d.add("ramp", "ramp", slope=1.0)
    d.add("int", "integrator", method=method)
    d.connect("ramp.y", "int.u")
    return d


@pytest.mark.parametrize(
    ("method", "expected"),
    [
        # sum of Ts * (j Ts) over j < k
        ("forward_euler", lambda k: Ts**2 * k * (k - 1) / 2),
        # sum over j <= k
        ("backward_euler", lambda k: Ts**2 * k * (k + 1) / 2),
        # the trapezoidal rule integrates a ramp exactly: (k Ts)^2 / 2
        ("trapezoidal", lambda k: (k * Ts) ** 2 / 2),
    ],
)
def test_discrete_integrator_of_a_ramp(method, expected):
    results = run(ramp_into(method), Ts, 200)
    k = np.arange(200)
    np.testing.assert_allclose(results["int.y"], expected(k), rtol=1e-12, atol=1e-15)


def test_first_update_happens_at_t0():
    """A forward-Euler integrator of a unit step from t = 0 reads Ts at the second sample."""
    d = Diagram()
    d.add("one", "step", step_time=0.0)
    d.add("int", "integrator")
    d.connect("one.y", "int.u")
    y = run(d, Ts, 4)["int.y"]
    np.testing.assert_allclose(y, [0.0, Ts, 2 * Ts, 3 * Ts], rtol=1e-15)


def test_zoh_double_integrator_equals_exact_samples():
    """Piecewise-constant force on 1/s^2: exact position and velocity at the samples."""
    rng = np.random.default_rng(1)
    force = rng.normal(size=300)
    d = Diagram()
    d.add("u", "table", values=force)
    d.add("plant", "lti", A=[[0.0, 1.0], [0.0, 0.0]], B=[[0.0], [1.0]], C=np.eye(2), D=0.0)
    d.connect("u.y", "plant.u")
    y = run(d, Ts, 300)["plant.y"]
    position, velocity = np.zeros(300), np.zeros(300)
    for k in range(299):
        position[k + 1] = position[k] + velocity[k] * Ts + force[k] * Ts**2 / 2
        velocity[k + 1] = velocity[k] + force[k] * Ts
    np.testing.assert_allclose(y[:, 0], position, rtol=1e-11, atol=1e-15)
    np.testing.assert_allclose(y[:, 1], velocity, rtol=1e-11, atol=1e-15)


def closed_loop(gain: float) -> Diagram:
    """Unit step into a P controller on a ZOH integrator plant 1/s, unity feedback."""
    d = p_loop(gain)
    d.add("ref", "step")
    d.connect("ref.y", "err.u1")
    return d


def test_feedback_loop_has_its_closed_form_response():
    """y[k] = 1 - (1 - K Ts)^k: the loop through the non-feedthrough plant adds no delay."""
    gain = 20.0
    y = run(closed_loop(gain), Ts, 100)["plant.y"]
    np.testing.assert_allclose(y, 1 - (1 - gain * Ts) ** np.arange(100), rtol=1e-12, atol=1e-15)


def test_python_mode_equals_compiled_mode():
    compiled, python = build_both(closed_loop(7.0), Ts)
    assert_same_results(compiled.run(samples=64), python.run(samples=64))


def test_a_python_mode_system_compiled_runs_as_a_compiled_build():
    """System.compiled(): what ltvff's jobs compile after checking a python-mode build."""
    compiled, python = build_both(closed_loop(7.0), Ts)
    assert compiled.compiled() is compiled
    made = python.compiled()
    assert (made.mode, python.mode) == ("compiled", "python")
    assert made.digest == compiled.digest and made.loop is not python.loop
    assert_same_results(compiled.run(samples=64), made.run(samples=64))
    np.testing.assert_allclose(
        made.run(samples=64)["plant.y"], 1 - (1 - 7.0 * Ts) ** np.arange(64), rtol=1e-12
    )


def test_delays_shift_by_k_samples():
    d = Diagram()
    d.add("src", "ramp", slope=1.0, initial=1.0)
    d.add("z3", "delay", samples=3, initial=-5.0)
    d.add("z1", "delay")
    d.connect("src.y", "z3.u")
    d.connect("z3.y", "z1.u")
    results = run(d, Ts, 20)
    u = 1.0 + np.arange(20) * Ts
    np.testing.assert_array_equal(results["z3.y"], np.r_[[-5.0] * 3, u[:-3]])
    np.testing.assert_array_equal(results["z1.y"], np.r_[0.0, [-5.0] * 3, u[:-4]])


def test_vector_delay_ring_buffer():
    d = Diagram()
    d.add("src", "table", values=np.arange(40.0).reshape(20, 2))
    d.add("z", "delay", samples=4, width=2)
    d.connect("src.y", "z.u")
    y = run(d, Ts, 20)["z.y"]
    np.testing.assert_array_equal(y[4:], np.arange(40.0).reshape(20, 2)[:-4])
    np.testing.assert_array_equal(y[:4], 0.0)


def test_multirate_diagram_against_hand_sequence():
    """A ramp sampled by a gain at rate 3 (held between) and a delay at rate 2."""
    d = Diagram()
    d.add("k", "ramp", slope=1.0 / Ts)  # the sample index k
    d.add("slow", "gain", gain=10.0, rate=3)
    d.add("z", "delay", rate=2)
    d.connect("k.y", "slow.u")
    d.connect("slow.y", "z.u")
    results = run(d, Ts, 12)
    k = np.arange(12)
    slow = 10.0 * (k // 3 * 3)
    # the delay samples its input at even k, outputs the previous even sample's input
    z = np.array([0.0 if j < 2 else slow[(j // 2 - 1) * 2] for j in k])
    np.testing.assert_allclose(results["slow.y"], slow, rtol=1e-12)
    np.testing.assert_allclose(results["z.y"], z, rtol=1e-12)


def test_multirate_block_uses_its_own_sample_time():
    """A forward-Euler integrator at rate 4 integrates with dt = 4 Ts."""
    d = Diagram()
    d.add("one", "constant", value=1.0)
    d.add("int", "integrator", rate=4)
    d.connect("one.y", "int.u")
    y = run(d, Ts, 13)["int.y"]
    np.testing.assert_allclose(y, 4 * Ts * (np.arange(13) // 4), rtol=1e-12)


@pytest.mark.parametrize("method", ["zoh", "tustin"])
def test_lti_block_matches_scipy_discretisation(method):
    """A scipy.signal system object, discretised, driven by a sine: scipy's dlsim agrees."""
    system = scipy.signal.lti([1.0, 3.0], [1.0, 2.0, 5.0])
    d = Diagram()
    d.add("src", "sine", frequency_hz=2.0)
    d.add("plant", "lti", system=system, method=method)
    d.connect("src.y", "plant.u")
    y = run(d, Ts, 400)["plant.y"]
    t = np.arange(400) * Ts
    discrete = system.to_discrete(Ts, method="bilinear" if method == "tustin" else "zoh")
    _, expected = scipy.signal.dlsim(discrete, np.sin(2 * np.pi * 2.0 * t))
    np.testing.assert_allclose(y, expected[:, 0], rtol=1e-9, atol=1e-12)


def test_sources_evaluate_their_formulas():
    d = Diagram()
    d.add("c", "constant", value=[1.0, -2.0])
    d.add("s", "step", step_time=0.05, initial=1.0, final=3.0)
    d.add("r", "ramp", slope=2.0, start_time=0.1, initial=0.5)
    d.add("w", "sine", amplitude=2.0, frequency_hz=5.0, phase=0.3, bias=1.0)
    d.add("tab", "table", times=[0.0, 0.1, 0.2], values=[0.0, 1.0, 3.0])
    d.add("hold", "table", times=[0.0, 0.1, 0.2], values=[0.0, 1.0, 3.0], interpolation="hold")
    results = run(d, Ts, 30)
    t = np.arange(30) * Ts
    np.testing.assert_array_equal(results["c.y"], np.tile([1.0, -2.0], (30, 1)))
    np.testing.assert_array_equal(results["s.y"], np.where(t >= 0.05, 3.0, 1.0))
    np.testing.assert_allclose(results["r.y"], 0.5 + 2.0 * np.maximum(t - 0.1, 0), atol=1e-15)
    np.testing.assert_allclose(
        results["w.y"], 1 + 2 * np.sin(2 * np.pi * 5 * t + 0.3), rtol=1e-13, atol=1e-14
    )
    np.testing.assert_allclose(results["tab.y"], np.interp(t, [0, 0.1, 0.2], [0, 1, 3]), atol=1e-13)
    np.testing.assert_array_equal(results["hold.y"], np.select([t >= 0.2, t >= 0.1], [3.0, 1.0]))


def test_arithmetic_blocks():
    d = Diagram()
    d.add("a", "constant", value=[2.0, -3.0])
    d.add("b", "constant", value=[4.0, 0.5])
    d.add("m", "gain", gain=[[1.0, 2.0], [3.0, 4.0], [0.0, -1.0]])
    d.add("p", "product", ops="*/", width=2)
    d.add("s", "sum", signs="+-+", width=2)
    d.add("sat", "saturation", lower=-1.0, upper=[1.0, 5.0], width=2)
    d.connect("a.y", "m.u")
    d.connect("a.y", "p.u1")
    d.connect("b.y", "p.u2")
    d.connect("a.y", "s.u1")
    d.connect("b.y", "s.u2")
    d.connect("p.y", "s.u3")
    d.connect("b.y", "sat.u")
    results = run(d, Ts, 2)
    np.testing.assert_allclose(results["m.y"][0], [-4.0, -6.0, 3.0])
    np.testing.assert_allclose(results["p.y"][0], [0.5, -6.0])
    np.testing.assert_allclose(results["s.y"][0], [2 - 4 + 0.5, -3 - 0.5 - 6])
    np.testing.assert_allclose(results["sat.y"][0], [1.0, 0.5])


def test_state_space_block_runs_its_recursion():
    A = np.array([[0.9, 0.1], [-0.2, 0.8]])
    B = np.array([[1.0], [0.5]])
    C = np.array([[1.0, -1.0]])
    D = np.array([[0.25]])
    rng = np.random.default_rng(3)
    u = rng.normal(size=50)
    d = Diagram()
    d.add("u", "table", values=u)
    d.add("ss", "state_space", A=A, B=B, C=C, D=D, x0=[1.0, 2.0])
    d.connect("u.y", "ss.u")
    y = run(d, Ts, 50)["ss.y"]
    x, expected = np.array([1.0, 2.0]), []
    for k in range(50):
        expected.append(C @ x + D[0] * u[k])
        x = A @ x + B[:, 0] * u[k]
    np.testing.assert_allclose(y, np.ravel(expected), rtol=1e-12)
