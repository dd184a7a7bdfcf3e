"""The PID block against scipy's dlsim of its Tustin map, and its build-time stability warning."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
import scipy.signal

from blocks import Block, BuildError, Diagram, Param, Results, kernel
from controllers.margins import unstable_positions
from controllers.pid import PIDGains, loop_shaped_pid, tustin
from controllers.pid_blocks import PID, LoopStabilityWarning
from controllers.poi_blocks import PoiCosine
from plants.lti import FrozenBeamPlant
from plants.parameters import BeamParameters

TS = 1e-4
N = 2000
BEAM = BeamParameters()
EXPLICIT = {"kp": 2e4, "ki": 3e5, "kd": 40.0, "derivative_pole": 2e3, "lowpass": 5e3}
ERROR = np.random.default_rng(4).normal(size=N) * 1e-6


@pytest.fixture(scope="module")
def run() -> Results:
    """Three PIDs (loop-shaped, prewarped, explicit gains) on one random error sequence."""
    d = Diagram("pids")
    d.add("e", "table", values=ERROR)  # one row per sample
    d.add("shaped", PID())
    d.add("prewarped", PID(prewarp_hz=100.0, rate=2))
    d.add("explicit", PID(**EXPLICIT, lowpass_damping=0.5))
    for name in ("shaped", "prewarped", "explicit"):
        d.connect("e.y", f"{name}.e")
    return d.build(Ts=TS).run(samples=N)


def dlsim(gains: PIDGains, dt: float, e: np.ndarray, prewarp_hz: float | None = None) -> np.ndarray:
    """scipy's simulation of controllers.pid.tustin at sample time dt."""
    A, B, C, D = tustin(gains, dt, prewarp_hz)
    return scipy.signal.dlsim((A, B, C, D, dt), e)[1][:, 0]


def test_loop_shaped_pid_is_its_tustin_map(run: Results) -> None:
    """The default PID (100 Hz crossover, rigid mass of Table I) equals dlsim of its Tustin map."""
    expected = dlsim(loop_shaped_pid(BEAM.mass), TS, ERROR)
    np.testing.assert_allclose(
        run["shaped.u"], expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max()
    )


def test_prewarped_pid_runs_at_its_own_rate(run: Results) -> None:
    """rate 2: Tustin at 2 Ts (prewarped), fed every other error sample, held in between."""
    expected = dlsim(loop_shaped_pid(BEAM.mass), 2 * TS, ERROR[::2], prewarp_hz=100.0)
    u = run["prewarped.u"]
    np.testing.assert_allclose(u[::2], expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
    np.testing.assert_array_equal(u[1::2], u[::2])


def test_explicit_gains_replace_the_loop_shaping(run: Results) -> None:
    """kp, ki, kd, derivative_pole, lowpass (and lowpass_damping) as PIDGains."""
    expected = dlsim(PIDGains(**EXPLICIT, lowpass_damping=0.5), TS, ERROR)
    np.testing.assert_allclose(
        run["explicit.u"], expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max()
    )


class UnknownPlant(Block):
    """A plant the stability check knows nothing of: y = 0 whatever the force."""

    type_name = "modal_beam"  # a beam's type name does not make a block a FrozenBeamPlant
    n_modes = Param(5, kind="integer")
    inputs = {"force": 1, "r_p": 1}
    outputs = {"y": 1}
    feedthrough = {"y": ()}

    @kernel
    def output(t, p, x, u, y):
        y.y[0] = 0.0


class StandInBeam(UnknownPlant):
    """A beam plant as the stability check sees it: a FrozenBeamPlant of Table I's beam."""

    def frozen_model(self) -> tuple[BeamParameters, int]:
        return BEAM, int(self.n_modes)


def loop(pid: PID, plant: Block | None = None) -> Diagram:
    """e = -y, u = PID e into the beam, the POI moving over [0, 0.2] m."""
    d = Diagram("loop")
    d.add("poi", PoiCosine())
    d.add("plant", StandInBeam() if plant is None else plant)
    d.add("err", "gain", gain=-1.0)
    d.add("pid", pid)
    d.connect("plant.y", "err.u")
    d.connect("err.y", "pid.e")
    d.connect("pid.u", "plant.force")
    d.connect("poi.r_p", "plant.r_p")
    return d


def test_unstable_loop_warns_naming_the_positions() -> None:
    """At 200 Hz crossover the loop with the first mode is unstable with the POI frozen at
    r_p <= 0.25 m: the build warns with the positions checked over the POI's [0, 0.2] m."""
    positions = np.linspace(0.0, 0.2, 5)
    expected = unstable_positions(
        BEAM, tustin(loop_shaped_pid(BEAM.mass, 200.0), TS), TS, positions
    )
    assert expected == pytest.approx(positions)
    with pytest.warns(LoopStabilityWarning, match=r"pid: .*around plant is unstable") as caught:
        loop(PID(crossover_hz=200.0)).build(Ts=TS, t_end=0.1)
    shown = re.search(r"r_p = ([-0-9., e]+) m", str(caught[0].message))
    assert shown is not None
    assert [float(r) for r in shown.group(1).split(",")] == pytest.approx(positions, abs=1e-4)


def test_only_frozen_beam_plants_are_checked() -> None:
    """The check finds its plants by the FrozenBeamPlant protocol: a block that does not
    implement it is not checked, whatever its type name."""
    assert isinstance(StandInBeam(), FrozenBeamPlant)
    assert not isinstance(UnknownPlant(), FrozenBeamPlant)
    with warnings.catch_warnings():
        warnings.simplefilter("error", LoopStabilityWarning)
        loop(PID(crossover_hz=200.0), UnknownPlant()).build(Ts=TS, t_end=0.1)


def test_default_loop_builds_without_warning() -> None:
    """The 100 Hz default is stable at every frozen position."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", LoopStabilityWarning)
        loop(PID()).build(Ts=TS, t_end=0.1)


@pytest.mark.parametrize(
    ("values", "key"),
    [
        ({"kd": 1.0}, "derivative_pole"),
        ({"mass": -1.0}, "mass"),
        ({"lowpass_damping": 0.0}, "lowpass_damping"),
        ({**EXPLICIT, "derivative_pole": -1.0}, "derivative_pole"),
    ],
)
def test_invalid_gains_name_the_parameter(values: dict[str, float], key: str) -> None:
    """kd without its pole, a non-physical mass or corner: a BuildError keyed by the name."""
    with pytest.raises(BuildError) as error:
        PID(**values)
    assert error.value.key == key


def test_prewarp_beyond_nyquist_is_refused() -> None:
    """Prewarping needs a frequency below Nyquist at the block's sample time."""
    d = Diagram("bad_prewarp")
    d.add("e", "constant", value=0.0)
    d.add("pid", PID(prewarp_hz=6e3))
    d.connect("e.y", "pid.e")
    with pytest.raises(BuildError, match="Nyquist") as error:
        d.build(Ts=TS)
    assert error.value.key == "pid.prewarp_hz"
