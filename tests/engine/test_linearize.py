"""System.linearize and System.lifted against closed forms: scipy's exact ZOH, analytic
derivatives, hand-derived multi-rate maps, and impulse responses run through the engine."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import scipy.linalg
import scipy.signal
from threadpoolctl import threadpool_limits

from blocks import Block, BuildError, Diagram, Spec, System, kernel
from blocks.linearize import LiftedMap, LinearModel
from ltvff.scenario import load_scenario

TS = 0.01
T_MODEL = 0.37  # sample 37: the sine sources have moved every state off zero by then
EXACT = 1e-13  # affine kernels: differences exact but for rounding, ~ a few eps of the values
FD = 1e-8  # central differences: rounding eps/h + truncation h^2 f'''/6, both ~ eps^(2/3)

OMEGA, ZETA = 30.0, 0.2  # the damped oscillator omega^2 / (s^2 + 2 zeta omega s + omega^2)
OSCILLATOR = (
    np.array([[0.0, 1.0], [-(OMEGA**2), -2.0 * ZETA * OMEGA]]),
    np.array([[0.0], [OMEGA**2]]),
    np.array([[1.0, 0.0]]),
    np.array([[0.0]]),
)
MIMO = (  # 3 states, 2 inputs, 2 outputs, with feedthrough
    np.array([[-1.0, 2.0, 0.0], [-2.0, -1.0, 0.5], [0.0, 0.0, -4.0]]),
    np.array([[1.0, 0.0], [0.0, 2.0], [1.0, -1.0]]),
    np.array([[1.0, 0.0, 1.0], [0.0, 3.0, -1.0]]),
    np.array([[0.5, 0.0], [0.2, -0.3]]),
)
PRE, POST, DIRECT = 2.5, -1.5, 0.25  # the gains around the oscillator
MIX = np.array([[1.0, 0.5], [-0.5, 2.0]])  # into the MIMO system
WIDE = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])  # after it


def zoh(system: tuple[np.ndarray, ...], dt: float) -> tuple[np.ndarray, ...]:
    """scipy's exact ZOH of a continuous (A, B, C, D) at dt."""
    A, B, C, D, _ = scipy.signal.cont2discrete(system, dt, method="zoh")
    return A, B, C, D


def assert_close(actual: np.ndarray, expected: np.ndarray, rtol: float) -> None:
    """Equal up to rtol times the largest entry of `expected` (entries near zero included)."""
    assert actual.shape == expected.shape
    scale = max(float(np.abs(expected).max(initial=0.0)), 1e-300)
    error = float(np.abs(actual - expected).max(initial=0.0))
    assert error <= rtol * scale, f"error {error:.3g} > {rtol:g} x {scale:.3g}"


def assert_model(model: LinearModel, expected: tuple[np.ndarray, ...], rtol: float) -> None:
    for name, actual, wanted in zip("ABCD", model, expected, strict=True):
        try:
            assert_close(actual, wanted, rtol)
        except AssertionError as exc:
            raise AssertionError(f"{name}: {exc}") from None


# --- 1. lti blocks against scipy's ZOH -------------------------------------------------------


@pytest.fixture(scope="module")
def lti_system() -> System:
    """sine -> PRE -> oscillator -> POST (+ DIRECT sine) -> out; sines -> MIX -> MIMO -> WIDE."""
    d = Diagram("lti_chain")
    d.add("src", "sine", amplitude=0.7, frequency_hz=3.0)
    d.add("pre", "gain", gain=PRE)
    d.add("osc", "lti", A=OSCILLATOR[0], B=OSCILLATOR[1], C=OSCILLATOR[2], D=OSCILLATOR[3])
    d.add("post", "gain", gain=POST)
    d.add("direct", "gain", gain=DIRECT)
    d.add("out", "sum", signs="++")
    for wire in ("src.y pre.u", "pre.y osc.u", "osc.y post.u", "src.y direct.u"):
        d.connect(*wire.split())
    d.connect("post.y", "out.u1")
    d.connect("direct.y", "out.u2")
    d.add("pair", "sine", amplitude=[1.0, 0.4], frequency_hz=[2.0, 5.0])
    d.add("mix", "gain", gain=MIX)
    d.add("mimo", "lti", A=MIMO[0], B=MIMO[1], C=MIMO[2], D=MIMO[3])
    d.add("wide", "gain", gain=WIDE)
    for wire in ("pair.y mix.u", "mix.y mimo.u", "mimo.y wide.u"):
        d.connect(*wire.split())
    return d.build(TS)


def test_oscillator_is_its_zoh_through_the_gains(lti_system: System) -> None:
    """From the sine's signal (read by PRE and DIRECT) to out: A, B, C, D of the exact ZOH
    with the gains multiplied in, D = POST D PRE + DIRECT; only the oscillator's states."""
    model = lti_system.linearize("src.y", "out.y", t=T_MODEL)
    A, B, C, D = zoh(OSCILLATOR, TS)
    assert_model(model, (A, PRE * B, POST * C, POST * D * PRE + DIRECT), EXACT)
    assert model.exact
    assert model.states == ("osc[0]", "osc[1]")
    assert (model.inputs, model.outputs) == (("src.y",), ("out.y",))
    assert model.dt == TS
    assert model.t == pytest.approx(T_MODEL, rel=1e-12)


def test_mimo_system_is_its_zoh_with_vector_ports(lti_system: System) -> None:
    """From MIX's 2-wide input port to the MIMO output and WIDE's 3-wide output."""
    model = lti_system.linearize("mix.u", ["mimo.y", "wide.y"], t=T_MODEL)
    A, B, C, D = zoh(MIMO, TS)
    expected = (A, B @ MIX, np.vstack([C, WIDE @ C]), np.vstack([D @ MIX, WIDE @ D @ MIX]))
    assert_model(model, expected, EXACT)
    assert model.exact
    assert model.inputs == ("mix.u[0]", "mix.u[1]")
    assert model.outputs == ("mimo.y[0]", "mimo.y[1]", "wide.y[0]", "wide.y[1]", "wide.y[2]")
    assert model.states == ("mimo[0]", "mimo[1]", "mimo[2]")


def test_all_states_keeps_the_unconnected_block_uncoupled(lti_system: System) -> None:
    """states='all': A is block-diagonal in both ZOHs, the oscillator neither driven nor read."""
    model = lti_system.linearize("mix.u", "mimo.y", t=T_MODEL, states="all")
    osc, mimo = zoh(OSCILLATOR, TS), zoh(MIMO, TS)
    expected = (
        scipy.linalg.block_diag(osc[0], mimo[0]),
        np.vstack([np.zeros((2, 2)), mimo[1] @ MIX]),
        np.hstack([np.zeros((2, 2)), mimo[2]]),
        mimo[3] @ MIX,
    )
    assert_model(model, expected, EXACT)
    assert model.states == ("osc[0]", "osc[1]", "mimo[0]", "mimo[1]", "mimo[2]")


# --- 2. nonlinear blocks: finite-difference Jacobians ----------------------------------------

U0, DIVISOR = 1.7, 0.6  # the operating point of the memoryless blocks


class Pendulum(Block):
    """Forward-Euler pendulum at the block's dt: theta+ = theta + dt w, w+ = w + dt (torque -
    sin theta); angle = theta. Nonlinear in its state, started away from rest."""

    type_name = "test_pendulum"
    inputs = {"torque": 1}
    outputs = {"angle": 1}
    state_size = 2
    feedthrough = {"angle": ()}

    def initial_state(self) -> np.ndarray:
        return np.array([2.0, 0.0])

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        return {"dt": np.array([dt])}

    @kernel
    def output(t, p, x, u, y):
        y.angle[0] = x[0]

    @kernel
    def update(t, p, x, u):
        theta = x[0]
        x[0] = theta + p.dt[0] * x[1]
        x[1] = x[1] + p.dt[0] * (u.torque[0] - np.sin(theta))


@pytest.fixture(scope="module")
def nonlinear_system() -> System:
    """u = U0 into u^2, u^3, u / DIVISOR, a saturation around u and one clipping it."""
    d = Diagram("nonlinear")
    d.add("src", "constant", value=U0)
    d.add("divisor", "constant", value=DIVISOR)
    d.add("square", "product", ops="**")
    d.add("cube", "product", ops="***")
    d.add("ratio", "product", ops="*/")
    d.add("linear", "saturation", lower=-1.0, upper=2.0)
    d.add("clipped", "saturation", lower=-1.0, upper=1.0)
    for reader in ("square.u1", "square.u2", "cube.u1", "cube.u2", "cube.u3", "ratio.u1"):
        d.connect("src.y", reader)
    d.connect("divisor.y", "ratio.u2")
    d.connect("src.y", "linear.u")
    d.connect("src.y", "clipped.u")
    return d.build(TS)


@pytest.fixture(scope="module")
def pendulum_system() -> System:
    """The pendulum driven by a sine."""
    d = Diagram("pendulum")
    d.add("torque", "sine", amplitude=0.5, frequency_hz=1.0)
    d.add("pendulum", Pendulum())
    d.connect("torque.y", "pendulum.torque")
    return d.build(TS)


def test_memoryless_jacobians_are_the_derivatives(nonlinear_system: System) -> None:
    """d/du of u^2, u^3, u/c and the saturation inside and beyond its limits, at u = U0."""
    outputs = ["square.y", "cube.y", "ratio.y", "linear.y", "clipped.y"]
    model = nonlinear_system.linearize("src.y", outputs, t=T_MODEL)
    expected = np.array([[2 * U0], [3 * U0**2], [1 / DIVISOR], [1.0], [0.0]])
    assert_close(model.D, expected, FD)
    assert model.states == ()
    assert not model.exact


def test_port_jacobian_of_a_quotient(nonlinear_system: System) -> None:
    """d(u1/u2)/du2 = -u1/u2^2 through the divisor's port alone."""
    model = nonlinear_system.linearize("ratio.u2", "ratio.y", t=T_MODEL)
    assert_close(model.D, np.array([[-U0 / DIVISOR**2]]), FD)
    assert not model.exact


def test_pendulum_jacobian_at_its_state(pendulum_system: System) -> None:
    """A = [[1, dt], [-dt cos theta, 1]], B = [0, dt], C = [1, 0] at the run's theta."""
    k = round(T_MODEL / TS)
    sim = pendulum_system.simulator()
    sim.advance(k)
    theta = sim.state("pendulum")[0]
    model = pendulum_system.linearize("pendulum.torque", "pendulum.angle", t=T_MODEL)
    expected = (
        np.array([[1.0, TS], [-TS * np.cos(theta), 1.0]]),
        np.array([[0.0], [TS]]),
        np.array([[1.0, 0.0]]),
        np.zeros((1, 1)),
    )
    assert_model(model, expected, FD)
    assert not model.exact
    assert model.states == ("pendulum[0]", "pendulum[1]")


# --- 3. multi-rate: the held output is state --------------------------------------------------

SLOW = (np.array([[-3.0]]), np.array([[2.0]]), np.array([[1.5]]), np.array([[0.5]]))
FAST = (
    np.array([[0.0, 1.0], [-400.0, -8.0]]),
    np.array([[0.0], [400.0]]),
    np.array([[1.0, 0.0]]),
    np.array([[0.3]]),
)
HELD_STATES = ("slow[0]", "slow.y[0] (held)", "fast[0]", "fast[1]")


@pytest.fixture(scope="module")
def multirate_system() -> System:
    """A sine into SLOW at rate 2 (it runs at even samples), its held output into FAST."""
    d = Diagram("multirate")
    d.add("src", "sine", amplitude=0.7, frequency_hz=3.0)
    d.add("slow", "lti", A=SLOW[0], B=SLOW[1], C=SLOW[2], D=SLOW[3], rate=2)
    d.add("fast", "lti", A=FAST[0], B=FAST[1], C=FAST[2], D=FAST[3])
    d.connect("src.y", "slow.u")
    d.connect("slow.y", "fast.u")
    return d.build(TS)


def one_step_models(runs: bool) -> tuple[np.ndarray, ...]:
    """The sample's map on [slow x, held slow y, fast x] when SLOW runs (its output is new,
    its state moves) and when it does not (the held output feeds FAST, SLOW stands still)."""
    As, Bs, Cs, Ds = zoh(SLOW, 2 * TS)
    Af, Bf, Cf, Df = zoh(FAST, TS)
    z = np.zeros
    if runs:
        A = np.block(
            [[As, z((1, 1)), z((1, 2))], [Cs, z((1, 1)), z((1, 2))], [Bf @ Cs, z((2, 1)), Af]]
        )
        return A, np.vstack([Bs, Ds, Bf @ Ds]), np.hstack([Df @ Cs, z((1, 1)), Cf]), Df @ Ds
    A = np.block([[np.eye(2), z((2, 2))], [z((2, 1)), Bf, Af]])
    return A, z((4, 1)), np.hstack([z((1, 1)), Df, Cf]), z((1, 1))


@pytest.mark.parametrize(("t", "runs"), [(0.1, True), (0.11, False)])
def test_multirate_one_step_maps(multirate_system: System, t: float, runs: bool) -> None:
    """Sample 10 (SLOW runs) and sample 11 (SLOW holds) are the hand-derived maps."""
    model = multirate_system.linearize("slow.u", "fast.y", t=t)
    assert model.states == HELD_STATES
    assert [s.endswith("(held)") for s in model.states] == [False, True, False, False]
    assert_model(model, one_step_models(runs), EXACT)
    assert model.exact


def test_multirate_period_is_the_zoh_of_the_period(multirate_system: System) -> None:
    """Over one period from a sample where SLOW runs, both blocks advance by their ZOH at 2 Ts,
    FAST driven by SLOW's output held over the period; the output held before it is unread."""
    first = multirate_system.linearize("slow.u", "fast.y", t=0.1)
    second = multirate_system.linearize("slow.u", "fast.y", t=0.11)
    A = second.A @ first.A
    B = second.A @ first.B + second.B
    As, Bs, Cs, Ds = zoh(SLOW, 2 * TS)
    Af, Bf, _, _ = zoh(FAST, 2 * TS)
    slow, fast = [0], [2, 3]
    assert_close(A[np.ix_(slow, slow)], As, EXACT)
    assert_close(B[slow], Bs, EXACT)
    assert_close(A[np.ix_(fast, fast)], Af, EXACT)
    assert_close(A[np.ix_(fast, slow)], Bf @ Cs, EXACT)
    assert_close(B[fast], Bf @ Ds, EXACT)
    assert not np.any(A[:, 1])


# --- 4. a signal with two readers vs one of its ports -----------------------------------------


@pytest.fixture(scope="module")
def fanout_system() -> System:
    """A sine read by two gains, 2 and -3."""
    d = Diagram("fanout")
    d.add("src", "sine", amplitude=0.7, frequency_hz=3.0)
    d.add("a", "gain", gain=2.0)
    d.add("b", "gain", gain=-3.0)
    d.connect("src.y", "a.u")
    d.connect("src.y", "b.u")
    return d.build(TS)


@pytest.mark.parametrize(
    ("name", "expected"), [("src.y", [[2.0], [-3.0], [1.0]]), ("a.u", [[2.0], [0.0], [0.0]])]
)
def test_signal_vs_port_perturbation(
    fanout_system: System, name: str, expected: list[list[float]]
) -> None:
    """The signal's perturbation reaches both readers and the signal read as an output; the
    port's reaches gain a only."""
    model = fanout_system.linearize(name, ["a.y", "b.y", "src.y"], t=T_MODEL)
    assert_close(model.D, np.array(expected), EXACT)
    assert model.A.shape == (0, 0)
    assert model.exact


# --- 5. the lifted map of a small LTI loop against impulse responses -------------------------

LOOP_TS, LOOP_SAMPLES = 0.05, 60
LoopLifted = tuple[LiftedMap, System, System]  # the map, the loop, the loop with a table


def disturbed_loop(injected: bool) -> Diagram:
    """ref - plant -> ctrl 5/(s + 4) -> plant (s^2 + s + 6)/(s^2 + 0.8 s + 9), D = 1; with
    `injected`, a table `dist` (one row per sample) added to the control signal."""
    d = Diagram("disturbed_loop" if injected else "loop")
    d.add("ref", "sine", amplitude=1.0, frequency_hz=0.5)
    d.add("err", "sum", signs="+-")
    d.add("ctrl", "lti", num=[5.0], den=[1.0, 4.0])
    d.add("plant", "lti", num=[1.0, 1.0, 6.0], den=[1.0, 0.8, 9.0])
    for wire in ("ref.y err.u1", "plant.y err.u2", "err.y ctrl.u"):
        d.connect(*wire.split())
    if injected:
        d.add("dist", "table", values=np.zeros(LOOP_SAMPLES))
        d.add("inject", "sum", signs="++")
        for wire in ("ctrl.y inject.u1", "dist.y inject.u2", "inject.y plant.u"):
            d.connect(*wire.split())
    else:
        d.connect("ctrl.y", "plant.u")
    return d


def table_run(system: System, table: str, values: np.ndarray, output: str) -> np.ndarray:
    """`output` along the system's run with the table source `table` playing `values`."""
    sim = system.simulator()
    sim.set_param(f"{table}.values", values)
    sim.advance(values.shape[0])
    return sim.results()[output]


@pytest.fixture(scope="module")
def loop_lifted() -> LoopLifted:
    """The lifted map from the control signal to the plant output, and both loops."""
    loop = disturbed_loop(injected=False).build(LOOP_TS)
    injected = disturbed_loop(injected=True).build(LOOP_TS)
    return loop.lifted("ctrl.y", "plant.y", t_end=LOOP_SAMPLES * LOOP_TS), loop, injected


def impulse_responses(injected: System, samples: int, output: str, table: str) -> np.ndarray:
    """Column j: the change of `output` when `table` plays a unit impulse at sample j."""
    base = table_run(injected, table, np.zeros(samples), output)
    return np.column_stack(
        [table_run(injected, table, np.eye(samples)[j], output) - base for j in range(samples)]
    )


def test_lifted_columns_are_the_impulse_responses(loop_lifted: LoopLifted) -> None:
    """J's columns are the engine's responses to an impulse added to the control signal,
    to rounding; a time-invariant loop gives a Toeplitz J with the plant's D = 1 on its
    diagonal."""
    lifted, _, injected = loop_lifted
    J = lifted.dense()
    assert J.shape == (LOOP_SAMPLES, LOOP_SAMPLES)
    assert_close(J, impulse_responses(injected, LOOP_SAMPLES, "plant.y", "dist"), EXACT)
    np.testing.assert_allclose(np.diag(J), 1.0, rtol=EXACT)
    assert_close(J, scipy.linalg.toeplitz(J[:, 0], np.zeros(LOOP_SAMPLES)), EXACT)
    assert lifted.exact


def test_lifted_nominal_is_the_unperturbed_run(loop_lifted: LoopLifted) -> None:
    lifted, loop, injected = loop_lifted
    y = loop.run(samples=LOOP_SAMPLES, progress=False)["plant.y"]
    np.testing.assert_allclose(lifted.y0[:, 0], y, rtol=0, atol=EXACT * np.abs(y).max())
    zero = table_run(injected, "dist", np.zeros(LOOP_SAMPLES), "plant.y")
    np.testing.assert_allclose(lifted.y0[:, 0], zero, rtol=0, atol=EXACT * np.abs(y).max())
    np.testing.assert_allclose(lifted.times, np.arange(LOOP_SAMPLES) * LOOP_TS, rtol=1e-15)


def test_lifted_apply_and_its_transpose(loop_lifted: LoopLifted) -> None:
    """apply(u) = J u = the engine's response to u; apply_transpose(e) = J^T e."""
    lifted, _, injected = loop_lifted
    J = lifted.dense()
    rng = np.random.default_rng(14)
    u, e = rng.standard_normal(LOOP_SAMPLES), rng.standard_normal(LOOP_SAMPLES)
    response = table_run(injected, "dist", u, "plant.y") - lifted.y0[:, 0]
    assert_close(lifted.apply(u)[:, 0], J @ u, EXACT)
    assert_close(lifted.apply(u)[:, 0], response, EXACT)
    assert_close(lifted.apply_transpose(e)[:, 0], J.T @ e, EXACT)


# --- 6. the paper's loop ----------------------------------------------------------------------

PAPER_COLUMNS = (0, 700, 2500)
PAPER_RTOL = 1e-9  # plant.y ~ 0.03 m rounds at ~1e-17 m per sample; a column peaks at ~4e-7 m
PaperLifted = tuple[LiftedMap, np.ndarray, System, System]  # the map, J, the loop, with a table


def table_force(spec: Spec, samples: int) -> Spec:
    """The spec with the feedforward replaced by a table of one force per sample (zeros)."""
    data = copy.deepcopy(spec.data)
    data["blocks"]["ff"] = {"type": "table", "values": [0.0] * samples}
    data["connect"] = [
        wire.replace("ff.u ->", "ff.y ->") for wire in data["connect"] if "-> ff." not in wire
    ]
    data["sim"]["log"] = ["err.y"]
    return Spec(data, spec.source, spec.extra_sections)


@pytest.fixture(scope="module")
def paper_lifted() -> PaperLifted:
    """The paper loop without feedforward: its lifted map from ff.u to err.y, J, the system,
    and the same loop with the force from a table."""
    spec = load_scenario(None, ["blocks.ff.type=ff_none"])
    system = spec.build()
    lifted = system.lifted("ff.u", "err.y")
    with threadpool_limits(1):  # dense()'s small products: threads only contend
        J = lifted.dense()
    return lifted, J, system, table_force(spec, lifted.samples).build()


@pytest.mark.parametrize("j", PAPER_COLUMNS)
def test_paper_lifted_columns_are_impulse_responses(paper_lifted: PaperLifted, j: int) -> None:
    """A 1 N impulse of force at sample j changes err.y by J's column j."""
    lifted, J, _, injected = paper_lifted
    impulse = np.zeros(lifted.samples)
    impulse[j] = 1.0
    column = table_run(injected, "ff", impulse, "err.y") - lifted.y0[:, 0]
    assert np.abs(J[:, j]).max() > 1e-7  # the rigid body moves: not a zero column
    assert_close(J[:, j], column, PAPER_RTOL)
    assert lifted.exact


def test_paper_lifted_nominal_is_the_run(paper_lifted: PaperLifted) -> None:
    lifted, _, system, injected = paper_lifted
    error = system.run(progress=False)["err.y"]
    zero = table_run(injected, "ff", np.zeros(lifted.samples), "err.y")
    assert_close(lifted.y0[:, 0], error, EXACT)
    assert_close(lifted.y0[:, 0], zero, EXACT)


# --- 7. errors and python-control ------------------------------------------------------------


@pytest.mark.parametrize(
    ("inputs", "outputs", "key", "listed"),
    [("nope.u", "a.y", "inputs", ["a.u", "b.u", "src.y"]), ("a.u", "a.q", "outputs", ["a.y"])],
)
def test_unknown_names_are_refused_listing_the_valid_ones(
    fanout_system: System, inputs: str, outputs: str, key: str, listed: list[str]
) -> None:
    with pytest.raises(BuildError) as error:
        fanout_system.linearize(inputs, outputs)
    assert error.value.key == key
    for name in listed:
        assert name in error.value.message


def test_unknown_states_choice_is_refused(fanout_system: System) -> None:
    with pytest.raises(BuildError, match="bogus") as error:
        fanout_system.linearize("a.u", "a.y", states="bogus")
    assert error.value.key == "states"


def test_to_control_is_a_sampled_state_space(lti_system: System) -> None:
    control = pytest.importorskip("control")
    model = lti_system.linearize("src.y", "out.y", t=T_MODEL)
    sampled = model.to_control()
    assert isinstance(sampled, control.StateSpace)
    assert sampled.dt == TS
    for ours, theirs in zip(model, (sampled.A, sampled.B, sampled.C, sampled.D), strict=True):
        np.testing.assert_array_equal(ours, theirs)


# --- a delay's read position ------------------------------------------------------------------


def test_delay_model_is_the_shift_register() -> None:
    """z^-2 on [slot 0, slot 1] at an odd sample (read position 1): y = slot 1, slot 1 <- u;
    the read position, an integer counter, is no state of the model (Block.counter_states)."""
    d = Diagram("delayed")
    d.add("src", "sine", amplitude=0.7, frequency_hz=3.0)
    d.add("late", "delay", samples=2)
    d.connect("src.y", "late.u")
    model = d.build(TS).linearize("late.u", "late.y", t=0.05)
    assert model.states == ("late[0]", "late[1]")
    slots = [0, 1]
    assert_close(model.A[np.ix_(slots, slots)], np.diag([1.0, 0.0]), EXACT)
    assert_close(model.B[slots], np.array([[0.0], [1.0]]), EXACT)
    assert_close(model.C[:, slots], np.array([[0.0, 1.0]]), EXACT)


@pytest.mark.parametrize("step", [0.0, -1e-3, float("nan")])
def test_a_step_that_is_no_positive_number_is_refused(fanout_system: System, step: float) -> None:
    with pytest.raises(BuildError) as error:
        fanout_system.linearize("a.u", "a.y", step=step)
    assert error.value.key == "step"


@pytest.mark.parametrize("inputs", [["a.y", "a.y"], ["src.y", "a.u"]])
def test_an_input_perturbed_twice_is_refused(fanout_system: System, inputs: list[str]) -> None:
    """a.y is read by no block: the twice is the signal's, not its readers'."""
    with pytest.raises(BuildError, match="perturbed twice") as error:
        fanout_system.linearize(inputs, "b.y")
    assert error.value.key == "inputs"
